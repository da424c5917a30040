"""The settings of the per-frame solvers, one frozen dataclass checked at construction.

:class:`FrameOptions` holds what a caller may tune: the Levenberg-Marquardt tolerances, the
parallax step's (:func:`vgraph.frame.parallax.fit_foe`), the feature budget and the threshold
on the predicted alpha/beta sigma that decides ``no_parallax``. The solve functions take one
(``options=``) and, as before it existed, the same names as keyword overrides
(:func:`frame_options`).
"""
from dataclasses import dataclass, fields, replace
from typing import Callable

import numpy as np

from .parallax import check_fit_options

#: Largest predicted standard deviation of alpha or beta, rad, with which a frame's angles are
#: still reported (else status ``no_parallax``, rates kept). 3.5 deg, chosen by measurement:
#: docs/tuning.md#per-frame-solvers.
MAX_WIND_SIGMA_RAD = float(np.deg2rad(3.5))
#: Iteration limit of the residual-form LM of J2 and J3 (J1 has its own,
#: :data:`vgraph.frame.j1.J1_MAX_ITER`), where :attr:`FrameOptions.max_iter` is None.
LM_MAX_ITER = 300
#: The Gram-matrix LM only brings the solution near the minimum; the residual form finishes.
GRAM_LM = {"gtol": 1e-7, "ftol": 1e-10, "max_iter": 100}


@dataclass(frozen=True)
class FrameOptions:
    """Settings of :func:`vgraph.frame.solve_frame` and :func:`vgraph.frame.solve_log`.

    Attributes
    ----------
    max_iter : int or None
        Iteration limit of the residual-form Levenberg-Marquardt run; None: the method's own
        (:data:`LM_MAX_ITER`, J1 :data:`vgraph.frame.j1.J1_MAX_ITER`).
    gtol, xtol : float
        Its gradient and step tolerances
        (:func:`vgraph.frame.least_squares.levenberg_marquardt_normal`).
    keep : float, int or None
        Features the parallax step uses (:func:`vgraph.frame.parallax.fit_foe`).
    weight : str or callable
        The parallax step's weighting (:func:`vgraph.frame.parallax.fit_foe`).
    min_parallax : float
        Translational flow, 1/s, below which a feature carries no direction: the parallax
        step's threshold, and J2's no-parallax test.
    max_features : int or None
        Features used per frame, :func:`vgraph.feature_selection.select_features` first; None:
        all.
    rng_seed : int
        Seed of that selection.
    max_wind_sigma_rad : float
        Largest predicted sigma of alpha or beta still reported, rad; ``inf``: never
        ``no_parallax`` for uncertainty.
    """

    max_iter: int | None = None
    gtol: float = 1e-10
    xtol: float = 1e-12
    keep: float | int | None = 0.25
    weight: str | Callable = "parallax2"
    min_parallax: float = 1e-6
    max_features: int | None = None
    rng_seed: int = 0
    max_wind_sigma_rad: float = MAX_WIND_SIGMA_RAD

    def __post_init__(self):
        if self.max_iter is not None and not _is_int(self.max_iter, 1):
            raise ValueError(f"max_iter must be a positive integer or None, got {self.max_iter!r}")
        for name in ("gtol", "xtol", "min_parallax"):
            if not _is_number(getattr(self, name), 0.0):
                raise ValueError(f"{name} must be a non-negative number, got "
                                 f"{getattr(self, name)!r}")
        check_fit_options(self.keep, self.weight)
        if self.max_features is not None and not _is_int(self.max_features, 1):
            raise ValueError(f"max_features must be a positive integer or None, got "
                             f"{self.max_features!r}")
        if not _is_int(self.rng_seed, 0):
            raise ValueError(f"rng_seed must be a non-negative integer, got {self.rng_seed!r}")
        try:
            sigma_ok = float(self.max_wind_sigma_rad) > 0  # inf allowed
        except (TypeError, ValueError):
            sigma_ok = False
        if not sigma_ok:
            raise ValueError(f"max_wind_sigma_rad must be a positive number, got "
                             f"{self.max_wind_sigma_rad!r}")

    def lm(self, max_iter=LM_MAX_ITER):
        """Keyword arguments of the residual-form LM; ``max_iter`` where :attr:`max_iter` is
        None."""
        return {"max_iter": max_iter if self.max_iter is None else self.max_iter,
                "gtol": self.gtol, "xtol": self.xtol}


#: The names :func:`frame_options` takes as keyword overrides.
OPTION_NAMES = frozenset(f.name for f in fields(FrameOptions))


def frame_options(options=None, **overrides):
    """``options`` (default :class:`FrameOptions()`) with the keyword ``overrides`` applied.

    Raises ``TypeError`` naming any override that is not a :class:`FrameOptions` field, and
    ``ValueError`` for a value the solvers do not take.
    """
    unknown = set(overrides) - OPTION_NAMES
    if unknown:
        raise TypeError(f"unknown option(s) {sorted(unknown)}; known: {sorted(OPTION_NAMES)}")
    if options is None:
        return FrameOptions(**overrides)
    if not isinstance(options, FrameOptions):
        raise TypeError(f"options must be a FrameOptions, got {type(options).__name__}")
    return replace(options, **overrides) if overrides else options


def _is_int(x, lowest):
    return (isinstance(x, (int, np.integer)) and not isinstance(x, (bool, np.bool_))
            and x >= lowest)


def _is_number(x, lowest):
    return (isinstance(x, (int, float, np.integer, np.floating))
            and not isinstance(x, (bool, np.bool_)) and x >= lowest)  # NaN fails
