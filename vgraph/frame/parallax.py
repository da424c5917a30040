"""The parallax-weighted focus-of-expansion step (Eqs. 27-31), division-free.

Given the translational flow ``(mu_T, nu_T)`` of every feature (measured flow minus the
rotational flow of estimated rates, Eqs. 27-28), each flow vector defines a line through its
feature, and all these lines pass through the FOE (Eq. 29). Eq. 30 divides by ``nu_T``; written
without the division, feature i's line in homogeneous form is

    c_i = (nu_T, -mu_T, mu_T * nu - nu_T * mu),      c_i . t = 0,

with ``t`` the translation direction in the paper's camera axes (FOE ``(t1/t3, t2/t3)``).
Divided by the parallax ``p_i = |(mu_T, nu_T)|``, ``c_i . (mu_F, nu_F, 1)`` is the perpendicular
distance from the FOE to the line. The FOE minimises ``sum_i w(p_i) * dist_i^2`` over the
features with the largest parallax. Weight functions (``weight=``), larger parallax weighing
more as the paper asks:

* ``"parallax2"`` (default): ``w = p^2``. This is the division-free Eq. 30 itself, unweighted:
  ``sum (c_i . (mu_F, nu_F, 1))^2``. A flow vector's direction error is (noise / p), so its line's
  distance error is (noise * r / p), ``r`` the feature's distance from the FOE: ``p^2`` is the
  inverse variance up to the ``r^2`` factor.
* ``"inverse_variance"``: ``w = p^2 / r^2``, with ``r`` from a first ``"parallax2"`` solve (two
  linear solves, no iteration): the maximum-likelihood weighting for isotropic flow noise.
* ``"parallax"``: ``w = p``; ``"uniform"``: ``w = 1`` (plain geometric distances).
* a callable ``w(p) -> array`` of non-negative weights, shape of ``p``.

The minimisation is linear. It is solved in the FOE plane (``t3 = 1``, the paper's unknowns) when
the FOE is within about 87 degrees of the optical axis, otherwise homogeneously on the unit sphere
(smallest eigenvector), which stays well posed as ``t3 -> 0``. The sign of ``t`` is chosen so that
translational flow expands away from the FOE (``u/d > 0``), which rejects the mirror solution.
"""
import math

import numpy as np

from .least_squares import eigh_small, solve_small
from vgraph.datasets.status import Status

#: Below this ``|t3|`` (unit ``t``) the FOE-plane solve is replaced by the homogeneous one.
PLANE_MIN_T3 = 0.05

_EYE2 = np.eye(2)
_EYE32 = np.eye(3)[:, :2]
#: The named weight functions of :func:`fit_foe` (see the module docstring).
WEIGHTS = ("parallax2", "inverse_variance", "parallax", "uniform")


def _keep_count(n, keep):
    """Number of features kept by ``keep`` (fraction in (0, 1], count >= 1, or None: all)."""
    if keep is None:
        return n
    if isinstance(keep, (bool, np.bool_)):
        raise ValueError(f"keep must be a fraction in (0, 1], a count >= 1 or None, got {keep!r}")
    if isinstance(keep, (int, np.integer)):
        if keep < 1:
            raise ValueError(f"keep must be a count >= 1, got {keep}")
        k = int(keep)
    else:
        keep = float(keep)
        if not 0.0 < keep <= 1.0:
            raise ValueError(f"keep as a fraction must be in (0, 1], got {keep}")
        k = int(np.ceil(keep * n))
    # at least five lines (or all there are) so a few bad vectors cannot decide the FOE alone
    return min(n, max(k, 5))


def _weights(weight, p):
    if callable(weight):
        w = np.asarray(weight(p), dtype=float)
        if w.shape != p.shape or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weight(p) must return finite non-negative weights, one per feature")
        return w
    if weight in ("parallax2", "inverse_variance"):
        return p * p
    if weight == "parallax":
        return p.copy()
    if weight == "uniform":
        return np.ones_like(p)
    raise ValueError(f"weight must be one of {WEIGHTS} or a callable, got {weight!r}")


def check_fit_options(keep, weight):
    """Raise the ``ValueError`` :func:`fit_foe` would for a ``keep`` or ``weight`` it does not
    take, before any flow is at hand."""
    _keep_count(1, keep)
    if not callable(weight) and weight not in WEIGHTS:
        raise ValueError(f"weight must be one of {WEIGHTS} or a callable, got {weight!r}")


def _solve_lines(n_lines, w):
    """Weighted least-squares common point of lines ``n_lines`` (unit normals), unit ``t``.

    Returns ``t`` (shape (3,), sign arbitrary), the eigenvalues of the weighted scatter matrix
    (ascending), and which form was used.
    """
    M = (n_lines * w[:, None]).T @ n_lines
    with np.errstate(invalid="ignore"):
        evals, evecs = eigh_small(M)
    if not np.isfinite(evals).all():
        raise np.linalg.LinAlgError("Eigenvalues did not converge")
    t = evecs[:, 0]
    form = "homogeneous"
    if abs(t[2]) >= PLANE_MIN_T3:
        with np.errstate(invalid="ignore"):  # singular: NaN, stay homogeneous
            F = solve_small(M[:2, :2], -M[:2, 2])
        if np.isfinite(F).all():
            t = np.array([F[0], F[1], 1.0])
            t /= math.sqrt(t @ t)
            form = "plane"
    return t, evals, form


def fit_foe(mu, nu, mu_T, nu_T, keep=0.25, weight="parallax2", min_parallax=1e-6):
    """Translation direction from translational flow (the parallax step, Eqs. 29-30).

    Parameters
    ----------
    mu, nu : array, shape (N,)
        Feature positions, paper image axes (normalised).
    mu_T, nu_T : array, shape (N,)
        Translational flow (measured flow minus rotational flow, Eqs. 27-28), 1/s.
    keep : float, int or None
        Features used, those with the largest parallax ``p = |(mu_T, nu_T)|``: a fraction in
        (0, 1] of them (default a quarter), a count, or None for all; never fewer than five (or
        N). Keeping all with ``"parallax2"`` reproduces J3's step-one FOE exactly (the same cost
        at fixed rates); the default is chosen by measurement: docs/tuning.md#per-frame-solvers.
    weight : str or callable
        Weight of each kept feature's squared FOE-to-line distance, see the module docstring.
    min_parallax : float
        Parallax, 1/s, below which a feature carries no direction; if no kept feature exceeds it,
        the FOE is not placed.

    Returns
    -------
    t : array, shape (3,)
        Unit translation direction, paper camera axes, signed so the flow expands away from the
        FOE; NaN when ``info["status"]`` is ``"no_parallax"``.
    info : dict
        ``status`` (``"ok"`` or ``"no_parallax"``: fewer than two usable lines, no parallax above
        ``min_parallax``, or all lines through one FOE-undetermining line), ``index`` (kept
        features, int array), ``weights`` (of the kept features), ``form`` (``"plane"`` or
        ``"homogeneous"``), ``foe`` (``(mu_F, nu_F)``, inf when ``t3 = 0``), ``cost`` (weighted
        sum of squared FOE-to-line distances times ``t3^2``, i.e. ``sum w (n_i . t)^2``).
    """
    arrays = [np.asarray(x, dtype=float) for x in (mu, nu, mu_T, nu_T)]
    if any(a.ndim != 1 or a.shape != arrays[0].shape for a in arrays):
        raise ValueError("mu, nu, mu_T, nu_T must be 1-D arrays of one length")
    mu, nu, mu_T, nu_T = arrays
    n = mu.size
    finite = np.isfinite(mu) & np.isfinite(nu) & np.isfinite(mu_T) & np.isfinite(nu_T)
    p_all = np.where(finite, np.hypot(mu_T, nu_T), -1.0)
    n_usable = int(np.count_nonzero(p_all > min_parallax))
    if n_usable < 2:
        return _no_parallax()
    k = min(_keep_count(n, keep), n_usable)
    # largest parallax first; stable so ties keep input order (deterministic)
    index = np.argsort(-p_all, kind="stable")[:k]
    m, v, a, b, p = mu[index], nu[index], mu_T[index], nu_T[index], p_all[index]
    lines = np.empty((k, 3))
    lines[:, 0], lines[:, 1], lines[:, 2] = b, -a, a * v - b * m
    lines /= p[:, None]
    w = _weights(weight, p)
    t, evals, form = _solve_lines(lines, w)
    if weight == "inverse_variance":
        # distance of each feature from the first-pass FOE, homogeneous: |(mu t3 - t1, nu t3 - t2)|
        r = np.hypot(m * t[2] - t[0], v * t[2] - t[1])
        w = w / np.maximum(r * r, 1e-12 * max(np.max(r * r), 1e-300))
        t, evals, form = _solve_lines(lines, w)
    if not evals[1] > 1e-12 * max(evals[2], 1e-300):
        return _no_parallax()
    expansion = a * (m * t[2] - t[0]) + b * (v * t[2] - t[1])
    if expansion.sum() < 0.0:
        t = -t
    res = lines @ t
    foe = (t[0] / t[2], t[1] / t[2]) if t[2] != 0.0 else (np.inf, np.inf)
    info = {"status": Status.OK, "index": index, "weights": w, "form": form, "foe": foe,
            "cost": float((w * res * res).sum())}
    return t, info


def _no_parallax():
    """:func:`fit_foe`'s answer when the FOE is not placed."""
    return np.full(3, np.nan), {"status": Status.NO_PARALLAX, "index": np.zeros(0, dtype=int),
                                "weights": np.zeros(0), "form": "none",
                                "foe": (np.nan, np.nan), "cost": np.nan}


def tangent_basis(t):
    """Orthonormal basis, shape (3, 2), of the plane perpendicular to the unit vector ``t``."""
    x, y, z = (float(c) for c in t)
    # t x e_k for the axis e_k along which t is smallest; written out because np.cross's
    # per-call overhead dominates on 3-vectors and this runs several times per frame
    ax, ay, az = abs(x), abs(y), abs(z)
    if ax <= ay and ax <= az:
        b1 = (0.0, z, -y)
    elif ay <= az:
        b1 = (-z, 0.0, x)
    else:
        b1 = (y, -x, 0.0)
    n = (b1[0] * b1[0] + b1[1] * b1[1] + b1[2] * b1[2]) ** 0.5
    b1 = (b1[0] / n, b1[1] / n, b1[2] / n)
    b2 = (y * b1[2] - z * b1[1], z * b1[0] - x * b1[2], x * b1[1] - y * b1[0])
    return np.array([[b1[0], b2[0]], [b1[1], b2[1]], [b1[2], b2[2]]])


def symmetric_eig2(a, b, c):
    """Eigen-decomposition of symmetric 2 x 2 matrices ``[[a, b], [b, c]]`` in closed form.

    What :func:`numpy.linalg.eigh` gives (up to the eigenvectors' signs) without its per-call
    overhead, for the many 2 x 2 information matrices of a frame.

    Parameters
    ----------
    a, b, c : float or array, shape (K,)
        Entries (``b`` off the diagonal).

    Returns
    -------
    evals : array, shape (2,) or (K, 2)
        Ascending.
    evecs : array, shape (2, 2) or (K, 2, 2)
        Unit eigenvectors in the columns, in the order of ``evals``.
    """
    a, b, c = (np.asarray(x, dtype=float) for x in (a, b, c))
    m, h = 0.5 * (a + c), 0.5 * (a - c)
    r = np.hypot(h, b)
    # the larger eigenvalue's vector is at angle th, tan(2 th) = 2 b / (a - c)
    th = 0.5 * np.arctan2(b, h)
    cs, sn = np.cos(th), np.sin(th)
    evals = np.empty(m.shape + (2,))
    evals[..., 0] = m - r
    evals[..., 1] = m + r
    evecs = np.empty(m.shape + (2, 2))
    evecs[..., 0, 0] = -sn
    evecs[..., 1, 0] = cs
    evecs[..., 0, 1] = cs
    evecs[..., 1, 1] = sn
    return evals, evecs


def foe_sensitivity(mu, nu, mu_T, nu_T, t, info, sigma_flow=None):
    """First-order sensitivity of :func:`fit_foe`'s direction to the translational flow.

    The direction ``t`` found by :func:`fit_foe` moves, for small changes of the translational
    flow, by ``dt = B @ (K_mu @ d mu_T + K_nu @ d nu_T)``. Derived from the weighted line fit
    ``min sum_i w_i (n_i . t)^2`` in the tangent plane of the unit sphere at ``t`` (valid for
    the plane and the homogeneous forms alike: they agree to first order). The weights, and
    which features are kept, are held fixed: at a well-fitting FOE their own change enters
    only at second order.

    Parameters
    ----------
    mu, nu, mu_T, nu_T : array, shape (N,)
        As given to :func:`fit_foe`.
    t : array, shape (3,)
        The unit direction :func:`fit_foe` returned (status ``ok``).
    info : dict
        Its ``info`` (``index``, ``weights``).

    Returns
    -------
    B : array, shape (3, 2)
        Tangent basis at ``t`` (:func:`tangent_basis`).
    K_mu, K_nu : array, shape (2, N)
        Sensitivity of the tangent-plane coordinates to ``mu_T`` and ``nu_T`` (zero columns for
        features not kept), 1 / (1/s).
    bias : array, shape (2,)
        Only if ``sigma_flow`` (flow noise std, 1/s) is given: the first-order shift of the
        tangent-plane coordinates that noise causes. A line's residual ``c_i . t`` has noise
        variance ``sigma^2 s_i^2 |g_i|^2`` (``g_i`` the feature's offset from the FOE), so the
        expected cost gains ``sigma^2 sum s_i^2 |g_i|^2``, pulling the FOE towards the kept
        features: ``bias = -(Jr^T Jr)^-1 grad / 2``.
    """
    mu, nu, mu_T, nu_T = (np.asarray(x, dtype=float) for x in (mu, nu, mu_T, nu_T))
    t = np.asarray(t, dtype=float)
    idx = np.asarray(info["index"], dtype=int)
    m, v, a, b = mu[idx], nu[idx], mu_T[idx], nu_T[idx]
    p = np.hypot(a, b)
    # residual r_i = s_i * (c_i . t), c_i = (b, -a, a v - b m), s_i = sqrt(w_i) / p_i fixed
    s = np.sqrt(np.asarray(info["weights"], dtype=float)) / p
    B = tangent_basis(t)
    c = np.empty((idx.size, 3))
    c[:, 0], c[:, 1], c[:, 2] = b, -a, a * v - b * m
    Jr = s[:, None] * (c @ B)                       # dr / d delta, (k, 2)
    g1, g2 = m * t[2] - t[0], v * t[2] - t[1]
    # c . t = a g2 - b g1: dr/da = s g2, dr/db = -s g1
    P = _solve_or_raise(Jr.T @ Jr, Jr.T)            # d delta = -P dr, (2, k)
    K_mu = np.zeros((2, mu.size))
    K_nu = np.zeros((2, mu.size))
    K_mu[:, idx] = -P * (s * g2)[None, :]
    K_nu[:, idx] = P * (s * g1)[None, :]
    if sigma_flow is None:
        return B, K_mu, K_nu
    s2 = s * s
    # the noise term depends on how the fit fixes the scale of t: sum s^2 |g|^2 with
    # t = (mu_F, nu_F, 1) in the plane form, with unit t in the homogeneous one
    if info.get("form") == "plane":
        h = np.array([t[0] / t[2], t[1] / t[2], 1.0])
        G1, G2 = m - h[0], v - h[1]
        grad_F = -2.0 * sigma_flow ** 2 * np.array([(s2 * G1).sum(), (s2 * G2).sum()])
        JF = s[:, None] * c[:, :2]
        N = JF.T @ JF
        bias_F = -0.5 * _solve_or_raise(_noise_free_normal(N, sigma_flow, s2), grad_F)
        dt_dF = (_EYE32 - t[:, None] * t[:2]) / math.sqrt(h @ h) * np.sign(t[2])
        bias = B.T @ dt_dF @ bias_F
    else:
        grad = 2.0 * sigma_flow ** 2 * (np.array([-(s2 * g1).sum(), -(s2 * g2).sum(),
                                                  (s2 * (g1 * m + g2 * v)).sum()]) @ B)
        L = np.zeros((idx.size, 3, 2))
        L[:, 0, 1], L[:, 1, 0], L[:, 2, 0], L[:, 2, 1] = 1.0, -1.0, v, -m
        LB = np.einsum("kij,ia->kaj", L, B)
        N = Jr.T @ Jr
        Nc = N - sigma_flow ** 2 * np.einsum("k,kaj,kbj->ab", s2, LB, LB)
        bias = -0.5 * np.linalg.solve(Nc if np.all(np.linalg.eigvalsh(Nc) > 0) else N, grad)
    return B, K_mu, K_nu, bias


def _noise_free_normal(N, sigma_flow, s2):
    """``N`` (2, 2) of the plane-form fit minus what isotropic noise adds to it in expectation
    (``sigma^2 sum s^2 I``: ``c[:2] = (nu_T, -mu_T)``), if that stays positive definite."""
    Nc = N - sigma_flow ** 2 * s2.sum() * _EYE2
    # positive definite: the smaller eigenvalue (symmetric_eig2's formula, on floats) > 0
    a, b, c = float(Nc[0, 0]), float(Nc[1, 0]), float(Nc[1, 1])
    return Nc if 0.5 * (a + c) - math.hypot(0.5 * (a - c), b) > 0 else N


def _solve_or_raise(a, b):
    """``np.linalg.solve(a, b)`` (``LinAlgError`` if singular), without its per-call overhead."""
    with np.errstate(invalid="ignore"):
        x = solve_small(a, b)
    if not np.isfinite(x).all() and np.isfinite(a).all() and np.isfinite(b).all():
        raise np.linalg.LinAlgError("Singular matrix")
    return x
