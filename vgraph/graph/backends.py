"""The optimisers behind the estimators, one small interface over three GTSAM drivers.

A backend receives one frame's factors at a time and gives the current estimate and marginal
covariances:

* ``add(graph, values, keys, t_s)``: frame's new factors, the initial values of its new keys,
  those keys and the frame's time, s;
* ``estimate()``: ``gtsam.Values`` of every key still held (computed once after each ``add``);
* ``marginal(key, n)``: the key's marginal covariance (n x n), NaN where GTSAM cannot give it;
* ``incremental``: whether ``estimate()`` after every frame is cheap (then the next frame may
  start from it).

:class:`BatchBackend` is Levenberg-Marquardt over everything added (offline);
:class:`ISAM2Backend` is ``gtsam.ISAM2`` updated per frame; :class:`FixedLagBackend` is
``gtsam.IncrementalFixedLagSmoother``, which marginalises keys older than its lag.
"""
import gtsam
import numpy as np

from vgraph.frame.least_squares import solve_small

from .parameters import FIRST_FRAME_EXTRA_UPDATES, LM_COST_DECREASE_PER_DIM, LM_RELATIVE_ERROR_TOL


#: Levenberg-Marquardt's damping: GTSAM's defaults (start, factor per step, the largest tried).
LM_LAMBDA_INITIAL, LM_LAMBDA_FACTOR, LM_LAMBDA_MAX = 1e-5, 10.0, 1e5
#: A step is taken if the cost falls by more than this share of what the linear model predicts.
LM_MIN_MODEL_FIDELITY = 1e-3


#: How many values of lambda :func:`levenberg_marquardt` keeps the damping factors of.
DAMPING_CACHE = 4


def _dims(values):
    """(key, tangent dimension) of every key of ``values``."""
    zero = values.zeroVectors()
    return [(key, len(zero.at(key))) for key in values.keys()]


def damped_descent(x, evaluation, cost, linearize, propose, max_iterations, absolute_tol):
    """Levenberg-Marquardt's damping schedule (GTSAM's defaults), for every driver below, as a
    generator: it yields each candidate whose evaluation it needs and is sent that back
    (:func:`run_descent` drives one; :func:`dense_levenberg_marquardt_many` several together).

    Parameters
    ----------
    x, evaluation
        The starting point and its evaluation (whatever ``cost`` and ``linearize`` read).
    cost : callable
        ``cost(evaluation) -> float``.
    linearize : callable
        ``linearize(x, evaluation) -> model``: what ``propose`` needs of the problem at ``x``.
    propose : callable
        ``propose(x, error, model, lam) -> (candidate, predicted_decrease, evaluation or
        None)``, or None where the system damped by ``lam`` cannot be solved; an evaluation
        already known (the same step again) spares the yield.
    max_iterations : int
    absolute_tol : float
        A step gaining less than this (or :data:`LM_RELATIVE_ERROR_TOL` of the cost) is the
        last.

    Returns
    -------
    The last point accepted (``x`` if no step lowers the cost), as the generator's value.
    """
    error = cost(evaluation)
    lam = LM_LAMBDA_INITIAL
    for _ in range(int(max_iterations)):
        model = linearize(x, evaluation)
        while True:
            step = propose(x, error, model, lam)
            if step is not None:
                candidate, predicted, new_evaluation = step
                if new_evaluation is None:
                    new_evaluation = yield candidate
                new_error = cost(new_evaluation)
                if predicted > 0 and (error - new_error) / predicted > LM_MIN_MODEL_FIDELITY:
                    lam = lam / LM_LAMBDA_FACTOR
                    break
            lam *= LM_LAMBDA_FACTOR
            if lam > LM_LAMBDA_MAX:
                return x  # no step lowers the cost: at the minimum
        decrease = error - new_error
        x, error, evaluation = candidate, new_error, new_evaluation
        if decrease <= absolute_tol or decrease <= LM_RELATIVE_ERROR_TOL * (error + decrease):
            break
    return x


def run_descent(descent, evaluate):
    """Drive a :func:`damped_descent` generator to its end, each candidate evaluated by
    ``evaluate(candidate)``; its last point accepted."""
    try:
        x = next(descent)
        while True:
            x = descent.send(evaluate(x))
    except StopIteration as stop:
        return stop.value


def levenberg_marquardt(graph, values, params, free_dims=None, cost=None):
    """``gtsam.Values`` minimising ``graph`` from ``values`` (at most ``params.max_iterations``).

    GTSAM's Levenberg-Marquardt (damping ``lambda I``, its default schedule), driven from
    Python: GTSAM's own optimizer hands every ``CustomFactor`` callback a copy of the whole
    ``Values``, which costs more than the factors themselves on a log of hundreds of frames
    (docs/tuning.md#attitude-in-stage-one); ``graph.linearize(values)`` on Python's values
    does not copy.

    Stops once a step gains less than :data:`LM_COST_DECREASE_PER_DIM` per tangent dimension:
    such gains are below what fitting the noise alone gives (chi^2 drops by ~1/2 per freed
    unknown), and past them LM only crawls along the weak-parallax frames' valleys.
    ``free_dims``: the dimensions that start away from their optimum, if fewer than all (a
    warm start where a few frames changed): the gain asked of a step is theirs, not the
    whole log's, or LM would stop before moving them. ``cost``: ``cost(values) -> float or
    None``, ``graph.error(values)`` computed faster (None: ask ``graph.error``).
    """
    error_of = graph.error if cost is None else (
        lambda v: _first_not_none(cost(v), graph.error, v))
    dims = values.dim() if free_dims is None else min(int(free_dims), values.dim())
    key_dims = _dims(values)
    # the damping factors' constant parts, once per dimension
    parts = {dim: (np.eye(dim), np.zeros(dim), gtsam.noiseModel.Unit.Create(dim))
             for dim in {d for _, d in key_dims}}
    # lam -> the damping factors of every key, for the last few lam (it moves a decade a try)
    damping = {}
    # the last try: its linear graph, its step's bytes, its result, its step
    last = [None, None, None, None]

    def damping_factors(lam):
        if lam not in damping:
            root = np.sqrt(lam)
            scaled = {dim: root * eye for dim, (eye, _, _) in parts.items()}
            factors = gtsam.GaussianFactorGraph()
            for key, dim in key_dims:
                _, zero, unit = parts[dim]
                factors.add(gtsam.JacobianFactor(key, scaled[dim], zero, unit))
            damping[lam] = factors
            if len(damping) > DAMPING_CACHE:
                del damping[next(iter(damping))]  # the oldest: each holds a factor per key
        return damping[lam]

    def eliminate(linear, lam):
        # the linear graph's factors shared, not copied (the same factors in the same order)
        damped = gtsam.GaussianFactorGraph()
        damped.push_back(linear)
        damped.push_back(damping_factors(lam))
        try:
            return damped.optimize()
        except RuntimeError:  # indefinite: damp harder
            return None

    # The last rejected try of the current linearisation while damping harder leaves its step
    # as it is: [linear graph, its step (vector), the try (candidate, predicted, cost), the
    # largest lambda known to give the same step].
    flat = [None, None, None, 0.0]

    def propose(x, error, linear, lam):
        if last[0] is linear and last[2] is not None and last[2][2] is not None:
            # asked again at the same linearisation: the last try was rejected
            if flat[0] is not linear or flat[2] is not last[2]:
                flat[:] = linear, last[3], last[2], 0.0
                if not _clearly_rejected(error, last[2]):
                    flat[0] = None
        elif last[0] is not linear:
            flat[0] = None
        if flat[0] is linear and lam <= flat[3]:
            return flat[2]  # the rejected step again (found below): rejected, no elimination
        delta = eliminate(linear, lam)
        if delta is None:
            return None
        vector = delta.vector()
        # After a rejected step LM damps ten times harder; while the damping is far below the
        # system's curvature the step comes out the same to the bit (up to 25 tries in a row
        # in a chunk's attitude pass), and so would its cost: not evaluated again.
        step = vector.tobytes()
        if last[0] is linear and last[1] == step:
            return last[2]
        change = _step_change(vector, flat[1]) if flat[0] is linear else np.inf
        if change <= FLAT_STEP_TOL:
            # Damped harder, the step is still the rejected one to FLAT_STEP_TOL (not to the
            # bit): its cost would be the same to far below the margin it was rejected by. The
            # damping's effect on the step grows with lambda, so the largest lambda still
            # giving it is found (an elimination or two, not one per decade); every try up to
            # it is rejected as this one.
            flat[3] = _largest_same_step(lambda l: eliminate(linear, l), lam, flat[1])
            return flat[2]
        candidate = x.retract(delta)
        last[:] = linear, step, (candidate, error - linear.error(delta), None), vector
        return last[2]

    def evaluate(candidate):
        e = error_of(candidate)
        if last[2] is not None and last[2][0] is candidate:
            last[2] = last[2][:2] + (e,)  # what the same step again will be told
        return e

    descent = damped_descent(values, error_of(values), float, lambda x, _: graph.linearize(x),
                             propose, params.max_iterations,
                             LM_COST_DECREASE_PER_DIM * float(dims))
    return run_descent(descent, evaluate)


def _first_not_none(value, fallback, *args):
    return fallback(*args) if value is None else value


#: Two steps of one linearisation are the same step if they differ by less than this share of
#: the rejected one's length (2-norm). A step's cost moves with it smoothly: on the long log's
#: attitude passes a change of 7e-5 moved a rejected step's gain by 3e-6 cost units against
#: a predicted gain of 4.6 (gain ratio 5e-7), far inside :data:`FLAT_MARGIN` (docs/tuning.md,
#: "End to end", session 8).
FLAT_STEP_TOL = 1e-4
#: A rejected step's gain ratio (actual over predicted decrease) at least this far below
#: :data:`LM_MIN_MODEL_FIDELITY`: the same step again is rejected again without its cost.
FLAT_MARGIN = 0.002


def _step_change(a, b):
    """How far step ``a`` lies from step ``b``, as a share of ``b``'s length (2-norm)."""
    return float(np.linalg.norm(a - b)) / max(float(np.linalg.norm(b)), 1e-300)


def _clearly_rejected(error, attempt):
    """Whether a try ``(candidate, predicted, cost)`` failed the gain test by
    :data:`FLAT_MARGIN` (or predicted no decrease)."""
    _, predicted, new_error = attempt
    if not predicted > 0:
        return True
    return (error - new_error) / predicted < LM_MIN_MODEL_FIDELITY - FLAT_MARGIN


def _largest_same_step(eliminate, lam, step):
    """The largest ``lam * 10**k`` (k >= 0, at most :data:`LM_LAMBDA_MAX`) whose damped step
    (``eliminate(lam) -> gtsam.VectorValues or None``) is still ``step`` (within
    :data:`FLAT_STEP_TOL`, :func:`_step_change`), given that ``lam``'s is; times ``1 + 1e-9``
    (a bound to compare lambdas with).

    In exact arithmetic the damped step's distance from a less damped one grows with lambda
    (in the system's eigenbasis each component is scaled by ``h / (h + lambda)``), so the
    lambdas giving the same step are one run from ``lam`` up. The exponent is doubled until
    the distance is well above the rounding (1e-12); while lambda is far below the curvature
    the distance grows in proportion to it, which says where the run ends: that lambda is
    checked (a decade lower until it holds). A run ended before that is bisected.
    """
    def change(k):
        delta = eliminate(lam * 10.0 ** k)
        return np.inf if delta is None else _step_change(delta.vector(), step)

    top = int(np.floor(np.log10(LM_LAMBDA_MAX / lam) + 1e-9))  # lam * 10**top <= LM_LAMBDA_MAX
    good, gap = 0, 1
    while good + gap <= top:
        probe = good + gap
        ch = change(probe)
        if ch > FLAT_STEP_TOL:
            break
        good, gap = probe, 2 * gap
        if ch >= 1e-12:  # measurable: extrapolate in proportion to lambda, then check
            k = min(top, good + int(np.floor(np.log10(FLAT_STEP_TOL / ch))))
            while k > good and change(k) > FLAT_STEP_TOL:
                k -= 1
            return lam * 10.0 ** k * (1.0 + 1e-9)
    bad = min(good + gap, top + 1)
    while bad - good > 1:
        mid = (good + bad) // 2
        good, bad = (mid, bad) if change(mid) <= FLAT_STEP_TOL else (good, mid)
    return lam * 10.0 ** good * (1.0 + 1e-9)


def _dense_descent(x0, retract, dim, max_iterations):
    """:func:`damped_descent` on a small problem's normal equations: yields each point whose
    rows and Jacobian it needs and is sent them back as ``(r, J)``; returns the last point
    accepted. A step's candidate is evaluated with its Jacobian, which the linearisation at it
    reuses once the step is taken (most are)."""
    eye = np.eye(dim)

    def linearize(x, rows):
        r, J = rows
        return r, J, J.T @ J, J.T @ r

    def propose(x, error, model, lam):
        r, J, JtJ, g = model
        # np.linalg.solve's LAPACK routine without its per-call checks (the same bytes); a
        # singular system gives NaN, as an indefinite one: damp harder
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            delta = -solve_small(JtJ + lam * eye, g)
        if not np.all(np.isfinite(delta)):
            return None
        model_rows = r + J @ delta
        predicted = error - 0.5 * float(model_rows @ model_rows)
        return retract(x, delta), predicted, None

    rows0 = yield x0
    return (yield from damped_descent(x0, rows0, lambda rows: 0.5 * float(rows[0] @ rows[0]),
                                      linearize, propose, max_iterations,
                                      LM_COST_DECREASE_PER_DIM * float(dim)))


def dense_levenberg_marquardt_many(rows_many, x0s, retract, dim, max_iterations):
    """:func:`levenberg_marquardt`'s schedule and stopping rule on small problems in numpy, each
    ending where it would alone (the same bytes), their points evaluated together.

    For frames solved alone (five unknowns): GTSAM's elimination of a five-dimensional system
    costs less than the Python around it, so the normal equations are solved here.

    Parameters
    ----------
    rows_many : callable
        ``rows_many([(p, x), ...]) -> [(r, J), ...]``: problem ``p``'s whitened rows (cost
        ``r.r / 2``) and their Jacobian in the tangent space (len(r), dim) at ``x``, for every
        pair asked (one numpy pass over them all).
    x0s : sequence
        Each problem's starting point, any object ``retract`` and ``rows_many`` understand.
    retract : callable
        ``retract(x, delta) -> x'``, ``delta`` shape (dim,).
    dim : int
        Tangent dimension.
    max_iterations : int

    Returns
    -------
    list
        Each problem's last point accepted.
    """
    runs = [_dense_descent(x0, retract, dim, max_iterations) for x0 in x0s]
    asked = {p: next(run) for p, run in enumerate(runs)}
    out = [None] * len(runs)
    while asked:
        pending = sorted(asked.items())
        asked = {}
        for (p, _), rows in zip(pending, rows_many(pending)):
            try:
                asked[p] = runs[p].send(rows)
            except StopIteration as stop:
                out[p] = stop.value
    return out


def covariance(cov_fn, key, n):
    """``cov_fn(key)`` as an n x n array, NaN if ``cov_fn`` is None or GTSAM cannot give it."""
    if cov_fn is None:
        return np.full((n, n), np.nan)
    try:
        return np.asarray(cov_fn(key), dtype=float)
    except RuntimeError:
        return np.full((n, n), np.nan)


def isam2_params(params):
    """``gtsam.ISAM2Params`` of :class:`~vgraph.graph.parameters.GraphParameters`: relinearise
    every update, keys moved by more than ``relinearize_threshold``."""
    p = gtsam.ISAM2Params()
    p.setRelinearizeThreshold(float(params.relinearize_threshold))
    p.relinearizeSkip = 1
    return p


class BatchBackend:
    """Levenberg-Marquardt over every frame added, run once when the estimate is asked for."""

    incremental = False

    def __init__(self, params):
        self.params = params
        self.graph, self.values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        self._result = None
        self._marginals = None
        #: Dimensions that start away from their optimum (None: all), for the stopping rule.
        self.free_dims = None
        #: ``cost(values)``: the graph's error computed faster, or None
        #: (:func:`levenberg_marquardt`).
        self.cost = None

    def add(self, graph, values, keys, t_s):
        self.graph.push_back(graph)
        self.values.insert(values)
        self._result = self._marginals = None

    def estimate(self):
        if self._result is None:
            self._result = levenberg_marquardt(self.graph, self.values, self.params,
                                               self.free_dims, self.cost)
        return self._result

    def marginal(self, key, n):
        if self._marginals is None:
            # the linear graph from Python's values: no copy per callback (as in LM)
            estimate = self.estimate()
            linear = self.graph.linearize(estimate)
            try:
                if estimate.dim() <= DENSE_MARGINALS_MAX_DIM:
                    self._marginals = DenseMarginals(linear, estimate)
                else:
                    banded = BandedMarginals(linear, estimate)
                    self._marginals = (banded if banded.positive_definite
                                       else gtsam.Marginals(linear, estimate))
            except RuntimeError:
                self._marginals = stiff_marginals(linear, estimate)
        return covariance(self._marginals.marginalCovariance if self._marginals else None,
                          key, n)


#: Up to this many dimensions a batch backend's marginals come from one dense inverse of the
#: information matrix (:class:`DenseMarginals`), above it from ``gtsam.Marginals`` key by key.
#: A dense inverse costs n^3 / 3 flops and 8 n^2 bytes (0.1 s and 32 MB at 2,000), against
#: ~3 ms per key for GTSAM where the chords' factors span 46 frames (their cliques are wide).
DENSE_MARGINALS_MAX_DIM = 2000


#: Up to this many dimensions a graph that ``gtsam.Marginals`` calls indeterminate gets its
#: marginals from the Jacobi-scaled dense inverse instead (:func:`stiff_marginals`): three
#: dense matrices of 8 n^2 bytes at once, 0.9 GB at 6,000 (an unchunked 750-frame log with
#: attitude keys; a chunk of a longer log has 2,400).
STIFF_MARGINALS_MAX_DIM = 6000


def stiff_marginals(linear, values):
    """:class:`DenseMarginals` of the Jacobi-scaled information, for a graph ``gtsam.Marginals``
    refused; False (every covariance NaN) where that fails too or the graph is larger than
    :data:`STIFF_MARGINALS_MAX_DIM`.

    GTSAM's elimination calls a stiff but well-posed system indeterminate: the attitude pass
    ties rotations by kinematics factors of a few microradians (information ~1e14) beside unit
    directions of information ~1e3 (seen with ``rate_psd`` 1.5e-3 on the paper flight: every
    frame's sigmas NaN). Scaled to a unit diagonal, the same matrix factors in double precision.
    """
    if values.dim() > STIFF_MARGINALS_MAX_DIM:
        return False
    try:
        marginals = DenseMarginals(linear, values, scaled=True)
    except RuntimeError:
        return False
    return marginals if marginals.positive_definite else False


class DenseMarginals:
    """Every key's marginal covariance from one dense inverse of a linear graph's information
    matrix, ``marginalCovariance(key)`` as ``gtsam.Marginals`` gives it (raising
    ``RuntimeError`` where the information is not positive definite).

    ``scaled``: factor ``D^-1 info D^-1`` (``D`` the square root of the diagonal) instead of
    ``info``, for matrices whose diagonal spans many orders of magnitude
    (:func:`stiff_marginals`)."""

    def __init__(self, linear, values, scaled=False):
        ordering, self._slices, at = gtsam.Ordering(), {}, 0
        for key, dim in _dims(values):
            ordering.push_back(key)
            self._slices[key] = slice(at, at + dim)
            at += dim
        info, _ = linear.hessian(ordering)
        if info.shape != (at, at):  # a key no factor touches: GTSAM's marginals skip it
            self._gtsam = gtsam.Marginals(linear, values)
            return
        self._gtsam = None
        self._scale = None
        info = 0.5 * (info + info.T)
        if scaled:
            d = np.sqrt(np.diag(info))
            if not np.all(d > 0):
                raise RuntimeError("information matrix not positive definite")
            info /= d[:, None]
            info /= d[None, :]
            self._scale = d
        try:
            L = np.linalg.cholesky(info)
            del info
            # info^-1 = L^-T L^-1: a key's block from its columns of L^-1 (lower triangular)
            self._L_inv = np.linalg.inv(L)
        except np.linalg.LinAlgError:
            self._L_inv = None

    @property
    def positive_definite(self):
        """Whether the covariances exist (GTSAM's, or the dense factorisation succeeded)."""
        return self._gtsam is not None or self._L_inv is not None

    def marginalCovariance(self, key):
        if self._gtsam is not None:
            return self._gtsam.marginalCovariance(key)
        if self._L_inv is None:
            raise RuntimeError("information matrix not positive definite")
        s = self._slices[key]
        cols = self._L_inv[s.start:, s]
        if self._scale is not None:  # info = D A D: info^-1 = D^-1 A^-1 D^-1
            cols = cols / self._scale[s]
        return cols.T @ cols


#: :class:`BandedMarginals` serves a graph only if its blocks (frames spanned by one factor)
#: hold at most this share of its dimensions; wider, ``gtsam.Marginals``.
BANDED_MAX_BLOCK_SHARE = 0.5


class BandedMarginals:
    """Every key's marginal covariance of a graph whose factors each span a few consecutive
    frames, ``marginalCovariance(key)`` as ``gtsam.Marginals`` gives it.

    The keys are ordered by frame (a key's symbol index) and cut into blocks of as many frames
    as the widest factor spans, so the information matrix is block tridiagonal; its diagonal
    blocks' inverses come from the forward Schur complements and the backward recursion of a
    Rauch-Tung-Striebel smoother, ``(n / b) * b^3`` flops for blocks of ``b`` dimensions,
    instead of a dense inverse's ``n^3`` or GTSAM's per-key shortcuts through wide cliques
    (the attitude pass's chord factors span 46 frames: ~30 ms per key). The information is
    Jacobi-scaled first (as :func:`stiff_marginals`). ``positive_definite`` False where the
    graph is not so banded (:data:`BANDED_MAX_BLOCK_SHARE`), a key has no factor, or a block
    is not positive definite: then use ``gtsam.Marginals``. Holds the dense information while
    it is built (8 n^2 bytes: 185 MB at 4,800 dimensions).
    """

    def __init__(self, linear, values):
        self._sigma = None
        dims = _dims(values)
        frame_of = {key: gtsam.Symbol(key).index() for key, _ in dims}
        dims.sort(key=lambda kd: (frame_of[kd[0]], kd[0]))
        ordering, self._slices, frames, at = gtsam.Ordering(), {}, [], 0
        for key, dim in dims:
            ordering.push_back(key)
            self._slices[key] = slice(at, at + dim)
            frames.extend([frame_of[key]] * dim)
            at += dim
        info, _ = linear.hessian(ordering)
        if info.shape != (at, at):
            return
        frames = np.asarray(frames)
        rows, cols = np.nonzero(info)
        span = int(np.max(np.abs(frames[rows] - frames[cols]))) if len(rows) else 0
        del rows, cols
        block = frames // max(1, span)  # frames within ``span`` lie in adjacent blocks
        edges = np.flatnonzero(np.diff(block)) + 1
        bounds = list(zip(np.r_[0, edges], np.r_[edges, at]))
        if max(b - a for a, b in bounds) > BANDED_MAX_BLOCK_SHARE * at:
            return
        info = 0.5 * (info + info.T)
        d = np.sqrt(np.diag(info))
        if not np.all(d > 0):
            return
        info /= d[:, None]
        info /= d[None, :]
        try:
            self._sigma = _block_tridiagonal_diagonal_inverse(info, bounds)
        except np.linalg.LinAlgError:
            return
        self._bounds, self._scale = bounds, d
        self._block_of = np.searchsorted(np.r_[edges, at], np.arange(at), side="right")

    @property
    def positive_definite(self):
        """Whether the covariances exist."""
        return self._sigma is not None

    def marginalCovariance(self, key):
        if self._sigma is None:
            raise RuntimeError("information matrix not positive definite")
        s = self._slices[key]
        b = self._block_of[s.start]
        a = self._bounds[b][0]
        block = self._sigma[b][s.start - a:s.stop - a, s.start - a:s.stop - a]
        d = self._scale[s]
        return block / d[:, None] / d[None, :]


def _block_tridiagonal_diagonal_inverse(info, bounds):
    """The diagonal blocks of ``info^-1`` for a symmetric positive definite ``info`` that is
    block tridiagonal over the index ranges ``bounds`` ((start, stop) per block, in order):
    forward Schur complements ``S_i = A_i - B_i S_{i-1}^-1 B_i^T`` (``B_i`` the block below
    the diagonal), then ``Sigma_i = S_i^-1 + G_i Sigma_{i+1} G_i^T`` with
    ``G_i = S_i^-1 B_{i+1}^T``. LinAlgError if a complement is not positive definite."""
    n = len(bounds)
    S_inv, gains = [], []
    prev = None
    for i, (a, b) in enumerate(bounds):
        A = info[a:b, a:b].copy()
        if prev is not None:
            pa, pb = bounds[i - 1]
            B = info[a:b, pa:pb]
            A -= B @ prev @ B.T
        L = np.linalg.cholesky(A)
        L_inv = np.linalg.inv(L)
        prev = L_inv.T @ L_inv
        S_inv.append(prev)
    sigma = [None] * n
    sigma[-1] = S_inv[-1]
    for i in range(n - 2, -1, -1):
        (a, b), (na, nb) = bounds[i], bounds[i + 1]
        G = S_inv[i] @ info[na:nb, a:b].T  # S_i^-1 B_{i+1}^T
        sigma[i] = S_inv[i] + G @ (sigma[i + 1] @ G.T)
    return sigma


class ISAM2Backend:
    """``gtsam.ISAM2`` updated once per frame, plus ``isam2_iterations - 1`` extra updates (and
    :data:`FIRST_FRAME_EXTRA_UPDATES` more on the first frame, which starts from the nominal
    guess); each update is one Gauss-Newton step on the affected keys."""

    incremental = True

    def __init__(self, params):
        self.params = params
        self.solver = self._make_solver()
        self._frames = 0
        self._result = None

    def _make_solver(self):
        return gtsam.ISAM2(isam2_params(self.params))

    def _update(self, graph, values, keys, t_s):
        self.solver.update(graph, values)

    def add(self, graph, values, keys, t_s):
        self._update(graph, values, keys, t_s)
        extra = self.params.isam2_iterations - 1
        if self._frames == 0:
            extra += FIRST_FRAME_EXTRA_UPDATES
        for _ in range(extra):
            self.solver.update()
        self._frames += 1
        self._result = None

    def estimate(self):
        if self._result is None:
            self._result = self.solver.calculateEstimate()
        return self._result

    def marginal(self, key, n):
        return covariance(self.solver.marginalCovariance, key, n)


class FixedLagBackend(ISAM2Backend):
    """``gtsam.IncrementalFixedLagSmoother`` of window ``lag_s`` (s), updated as
    :class:`ISAM2Backend`; each new key is stamped with its frame's time."""

    def __init__(self, params, lag_s):
        self.lag_s = float(lag_s)
        super().__init__(params)

    def _make_solver(self):
        return gtsam.IncrementalFixedLagSmoother(self.lag_s, isam2_params(self.params))

    def _update(self, graph, values, keys, t_s):
        self.solver.update(graph, values, {key: t_s for key in keys})
