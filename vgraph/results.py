"""Per-frame estimates, the common output of every estimator."""
from dataclasses import dataclass, field

import numpy as np

from vgraph.datasets.status import STATUSES_WITH_VALUES, Status  # noqa: F401 (re-exported)




@dataclass
class FrameEstimate:
    """One frame's estimate in body axes.

    Attributes
    ----------
    t_s : float
        Time, s.
    omega : array, shape (3,)
        Body rates (p, q, r), rad/s; NaN where there is no estimate.
    alpha, beta : float
        Angle of attack and sideslip, rad; NaN where there is no estimate.
    sigma_omega : array, shape (3,)
        Standard deviations of (p, q, r), rad/s; NaN where the method gives none.
    sigma_alpha, sigma_beta : float
        Standard deviations of alpha and beta, rad; NaN where the method gives none.
    n_features : int
        Features used.
    status : Status
        ``ok``, or why the frame has no estimate (e.g. ``too_few_features``).
    """

    t_s: float
    omega: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    alpha: float = np.nan
    beta: float = np.nan
    sigma_omega: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    sigma_alpha: float = np.nan
    sigma_beta: float = np.nan
    n_features: int = 0
    status: Status = Status.OK


def estimates_to_columns(estimates):
    """Column arrays (keys :data:`vgraph.datasets.flightlog.ESTIMATE_FILE_COLUMNS`) from a
    list of :class:`FrameEstimate`."""
    e = list(estimates)
    omega = np.array([x.omega for x in e], dtype=float).reshape(-1, 3)
    sig = np.array([x.sigma_omega for x in e], dtype=float).reshape(-1, 3)
    return {
        "t_s": np.array([x.t_s for x in e], dtype=float),
        "p_rad_s": omega[:, 0], "q_rad_s": omega[:, 1], "r_rad_s": omega[:, 2],
        "alpha_rad": np.array([x.alpha for x in e], dtype=float),
        "beta_rad": np.array([x.beta for x in e], dtype=float),
        "sigma_p_rad_s": sig[:, 0], "sigma_q_rad_s": sig[:, 1], "sigma_r_rad_s": sig[:, 2],
        "sigma_alpha_rad": np.array([x.sigma_alpha for x in e], dtype=float),
        "sigma_beta_rad": np.array([x.sigma_beta for x in e], dtype=float),
        "n_features": np.array([x.n_features for x in e], dtype=int),
        "status": np.array([x.status for x in e], dtype=object),
    }
