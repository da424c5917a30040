"""Initial values of stage one: where each frame's rates and translation direction start.

Candidates are the previous frame's values, the per-frame J3 solve and (first frame) the frame
solved alone from level flight; the one of least robust cost wins. On weak parallax the frame is
also solved alone from the direction pitched up and down (:func:`valley_candidates`), and a
frame no candidate explains is solved alone from the best one (:func:`initial_guess`).
"""
import gtsam
import numpy as np

from vgraph.factors import gtsam_factors as gf
from vgraph.factors.foe_residual import expands, foe_residual, translational_flow_estimate
from vgraph.factors.frames import velocity_direction_from_wind_angles, wind_angles_from_velocity
from vgraph.frame import solve_j3_rates

from .backends import dense_levenberg_marquardt_many
from .parameters import REFINE_MEDIAN_LOSS, VALLEY_SEARCH_MAX_SNR


def nominal_direction(R_body_paper):
    """Paper-camera-axis direction of the body x axis (flight at alpha = beta = 0)."""
    return R_body_paper.T @ np.array([1.0, 0.0, 0.0])


def wind_angles_of_direction(t_cam, R_body_paper):
    """(alpha, beta), rad, of the translation direction ``t_cam`` (paper camera axes)."""
    alpha, beta = wind_angles_from_velocity(R_body_paper @ np.asarray(t_cam, dtype=float))
    return np.array([float(alpha), float(beta)])


def direction_of_wind_angles(angles):
    """Body-axis unit velocity of ``angles = (alpha, beta)``, rad."""
    return velocity_direction_from_wind_angles(angles[0], angles[1])


def solve_frame(frame):
    """(omega_body, t_cam) of the per-frame J3 solve of a prepared frame, or None.

    ``t_cam`` is a unit vector (paper camera axes) with the flow streaming away from the FOE.
    None where the frame is not ``ok`` or J3 fails. Use the cached ``frame.j3_guess``.
    """
    if not frame.ok:
        return None
    try:
        omega_cam, t_cam, _ = solve_j3_rates(frame.flow)
    except (ValueError, np.linalg.LinAlgError, RuntimeError):
        return None
    omega_cam, t_cam = np.asarray(omega_cam, float), np.asarray(t_cam, float)
    if not (np.all(np.isfinite(omega_cam)) and np.all(np.isfinite(t_cam))
            and np.linalg.norm(t_cam) > 0):
        return None
    f = frame.flow
    if not expands(f.mu, f.nu, f.mu_dot, f.nu_dot, omega_cam, t_cam):
        t_cam = -t_cam  # the mirror solution of Eq. 38: flow must stream away from the FOE
    return frame.R_body_paper @ omega_cam, t_cam / np.linalg.norm(t_cam)


def frame_losses(frame, sigma_flow, params, omega_body, t_cam):
    """Stage one's robust loss of every feature of a frame at (omega_body, t_cam), shape (N,).

    ``sigma_flow``: the flow noise, 1/s; ``params``: the robust kernel and its threshold.
    """
    f, R = frame.flow, frame.R_body_paper
    e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ omega_body, t_cam, whiten=True)
    return gf.robust_loss(e / sigma_flow, params.robust_kernel, params.robust_threshold)


def refined_guess(frame, sigma_flow, params, omega0, t0):
    """(omega_body, t_cam) of the frame alone, by Levenberg-Marquardt from (omega0, t0) with a
    weak prior (``initial_rate_sigma``) on the rates.

    The graph of :func:`~vgraph.factors.gtsam_factors.rates_foe_frame_factor` and a
    ``PriorFactorVector``, solved in numpy (:func:`refined_guesses` with one start; rates, then
    the ``Unit3`` tangent; GTSAM's retractions): the same steps as
    :func:`~vgraph.graph.backends.levenberg_marquardt` on that graph, without GTSAM's per-call
    overhead on a five-dimensional system.
    """
    return refined_guesses(frame, sigma_flow, params, omega0, [t0])[0]


def _stacked_flow(flow, sigma_flow):
    return gf.stacked_features([(flow.mu, flow.nu, flow.mu_dot, flow.nu_dot)],
                               [np.full(len(flow), sigma_flow)])


def _flow_rows(rows_of, R, params, omega_body, unit, want_h):
    """Stage one's robust, whitened Eq. 38 rows of one flow and their Jacobians with respect
    to the body rates and ``unit``'s tangent."""
    Hd = np.zeros((3, 2), order="F")
    t = unit.point3(Hd)
    return gf.stacked_rows(rows_of, R, True, params.robust_kernel, params.robust_threshold,
                           R.T @ omega_body, t, Hd.reshape(6), want_h)


def frame_normal_equations(flow, R_body_paper, sigma_flow, params, omega_body, t_cam):
    """Gauss-Newton information and gradient of a flow's features under stage one's robust
    cost at (omega_body, t_cam), in (body rates, the tangent of ``gtsam.Unit3(t_cam)``).

    Parameters
    ----------
    flow : vgraph.flow.FrameFlow
    R_body_paper : array, shape (3, 3)
    sigma_flow : float
        Flow noise, 1/s.
    params : GraphParameters
        The robust kernel and its threshold.
    omega_body : array, shape (3,), body axes, rad/s
    t_cam : array, shape (3,), paper camera axes, unit

    Returns
    -------
    H : array, shape (5, 5)
        ``J^T J`` of the robustly weighted, whitened rows (chi-square units).
    g : array, shape (5,)
        ``J^T r``: half the cost's gradient.
    """
    if not len(flow):
        return np.zeros((5, 5)), np.zeros(5)
    r, J_w, J_t = _flow_rows(_stacked_flow(flow, sigma_flow), R_body_paper, params,
                             np.asarray(omega_body, float), gtsam.Unit3(np.asarray(t_cam, float)),
                             True)
    J = np.hstack([J_w, J_t])
    return J.T @ J, J.T @ r


def refined_guesses(frame, sigma_flow, params, omega0, starts):
    """:func:`refined_guess` of the frame from ``omega0`` and each direction of ``starts``, the
    solves run together (:func:`~vgraph.graph.backends.dense_levenberg_marquardt_many`: each
    step's rows of every solve in one numpy pass); the same bytes as one call each.

    Returns
    -------
    list of (omega_body, t_cam)
        One per start, in order.
    """
    return refined_guesses_many([(frame, omega0, starts)], sigma_flow, params)[0]


def refined_guesses_many(jobs, sigma_flow, params):
    """:func:`refined_guesses` of several frames, every solve of every frame run together (one
    numpy pass per step over the rows of all the solves still running); each the same bytes as
    alone.

    Parameters
    ----------
    jobs : list of (frame, omega0, starts)
        Frames of one log (one ``R_body_paper``), each with its rates to start from (body axes,
        rad/s) and its directions to start from (paper camera axes, unit).
    sigma_flow : float
        Flow noise, 1/s.
    params : GraphParameters

    Returns
    -------
    list of list of (omega_body, t_cam)
        Per job, one per start, in order.
    """
    if not jobs:
        return []
    R = jobs[0][0].R_body_paper
    problems = [(j, np.asarray(omega0, float), t0)  # (job, omega0, t0) per solve
                for j, (_, omega0, starts) in enumerate(jobs) for t0 in starts]
    if not problems:
        return [[] for _ in jobs]
    flows = [job[0].flow for job in jobs]
    # every solve's features stacked once; the solves still running are a subset of its rows
    full = gf.stacked_features([(flows[j].mu, flows[j].nu, flows[j].mu_dot, flows[j].nu_dot)
                                for j, _, _ in problems],
                               [np.full(len(flows[j]), sigma_flow) for j, _, _ in problems])
    rows_of = {}  # the last subset's rows (the set of running solves only shrinks)
    prior_sigma = float(params.initial_rate_sigma)
    kernel, k = params.robust_kernel, params.robust_threshold
    prior_J = np.hstack([np.eye(3) / prior_sigma, np.zeros((3, 2))])

    def subset(ps):
        if ps not in rows_of:
            rows_of.clear()
            rows_of[ps] = _stacked_subset(full, np.asarray(ps))
        return rows_of[ps]

    def rows_many(asked):
        n = len(asked)
        s_ = subset(tuple(p for p, _ in asked))
        state = np.empty((n, 12))  # per solve: R^T omega, t, the Unit3 basis (row-major)
        for m, (_, (omega, unit)) in enumerate(asked):
            Hd = np.zeros((3, 2), order="F")
            state[m, 3:6] = unit.point3(Hd)
            state[m, :3] = R.T @ omega
            state[m, 6:] = Hd.reshape(6)
        # one solve: its numbers as they are; more: repeated per row (the same products)
        cols = state[0] if n == 1 else np.repeat(state, s_["counts"] + 1, axis=0).T
        r, J_w, J_t = gf.stacked_rows(s_, R, True, kernel, k, cols[:3], cols[3:6], cols[6:],
                                      True)
        out = []
        for m, (p, (omega, _)) in enumerate(asked):
            a = s_["starts"][m]
            b = a + s_["counts"][m] + 1
            out.append((np.concatenate([r[a:b], (omega - problems[p][1]) / prior_sigma]),
                        np.vstack([np.hstack([J_w[a:b], J_t[a:b]]), prior_J])))
        return out

    def retract(x, delta):
        return x[0] + delta[:3], x[1].retract(delta[3:])

    solved = dense_levenberg_marquardt_many(rows_many, [(omega0, gtsam.Unit3(t0))
                                                        for _, omega0, t0 in problems],
                                            retract, 5, params.max_iterations)
    out = [[] for _ in jobs]
    for (j, _, _), (omega, unit) in zip(problems, solved):
        f = flows[j]
        t = unit.point3()
        if not expands(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ omega, t):
            t = -t  # the mirror solution of Eq. 38
        out[j].append((omega, t))
    return out


def _stacked_subset(full, ps):
    """The rows of :func:`~vgraph.factors.gtsam_factors.stacked_features` ``full`` of its frames
    ``ps`` (indices, increasing), as ``stacked_features`` of those frames alone gives them."""
    counts = full["counts"][ps]
    if len(ps) == len(full["counts"]):
        return full
    rows = np.repeat(np.isin(np.arange(len(full["counts"])), ps), full["counts"] + 1)
    loss_row = np.cumsum(counts + 1) - 1
    out = {name: full[name][rows] for name in ("mu", "nu", "mu_dot", "nu_dot", "sig", "feature")}
    out.update(A0=tuple(x[rows] for x in full["A0"]), A1=tuple(x[rows] for x in full["A1"]),
               counts=counts, starts=loss_row - counts,
               frame_of=np.repeat(np.arange(len(counts)), counts + 1), loss_row=loss_row)
    return out


def _valley_starts(frame, log, sigma_flow, omega, t):
    """The two directions :func:`valley_candidates` solves the frame from, or None where it
    does not search (the search off, no features, strong parallax)."""
    step = np.deg2rad(log.valley_search_deg)
    if step == 0 or not frame.ok:
        return None
    f, R = frame.flow, frame.R_body_paper
    mu_T, nu_T, _ = translational_flow_estimate(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ omega)
    if np.median(np.hypot(mu_T, nu_T)) >= VALLEY_SEARCH_MAX_SNR * sigma_flow:
        return None  # strong parallax: one valley; a frame's far minima are outliers' doing
    alpha, beta = wind_angles_of_direction(t, R)
    return [R.T @ direction_of_wind_angles((alpha + sign * step, beta)) for sign in (1.0, -1.0)]


def _valley_kept(log, t, solved):
    """Of the valley search's solutions ``solved``, those between half and twice its step from
    ``t``."""
    step = np.deg2rad(log.valley_search_deg)
    return [(w, t_alt) for w, t_alt in solved
            if np.cos(2.0 * step) <= np.dot(t_alt, t) <= np.cos(0.5 * step)]


def _valley_key(log, sigma_flow, omega, t):
    """What :func:`valley_candidates` of a frame is a function of, besides the frame."""
    return (np.asarray(omega, float).tobytes() + np.asarray(t, float).tobytes(),
            float(sigma_flow), log.valley_search_deg, log.params)


def valley_candidates(frame, log, sigma_flow, omega, t):
    """The frame solved alone from ``t`` pitched by +-``log.valley_search_deg`` (alpha changed).

    Where parallax is weak (median translational flow below :data:`VALLEY_SEARCH_MAX_SNR` flow
    sigmas) Eq. 38 has a second valley: pitch rate traded against alpha. Kept: solutions between
    half and twice the step from ``t``; nearer ones are ``t``'s own valley (taking them would
    swap the chain's start for the frame's noisier robust optimum), farther ones the frame's
    degenerate far-off-image FOEs. docs/tuning.md#graphparametersvalley_search_deg

    Looked up first in the frame's ``valleys`` (:func:`search_valleys_from_j3`: every frame's
    search from its J3 solve, run together).

    Returns
    -------
    list of (omega_body, t_cam)
        Empty with the search off, on a frame without features or on strong parallax.
    """
    found = frame.valleys.get(_valley_key(log, sigma_flow, omega, t))
    if found is not None:
        return list(found)
    starts = _valley_starts(frame, log, sigma_flow, omega, t)
    if starts is None:
        return []
    return _valley_kept(log, t, refined_guesses(frame, sigma_flow, log.params, omega, starts))


def search_valleys_from_j3(log, frames, sigma_flow):
    """:func:`valley_candidates` of each of ``frames`` (of ``log``) from its J3 solve, the
    solves of all of them run together (:func:`refined_guesses_many`), into each frame's
    ``valleys`` (the same bytes as one frame at a time).

    Ahead of stage one's chain of initial guesses, which asks for the search from the best
    candidate of each frame in turn: on the paper flight that is the J3 solve in 82% of the
    frames, and one numpy pass per step over every frame's rows costs less than the Python
    around one frame's two solves.
    """
    jobs, keys = [], []
    for frame in frames:
        guess = frame.j3_guess if frame.ok and log.params.use_frame_solver else None
        if guess is None:
            continue
        key = _valley_key(log, sigma_flow, *guess)
        if key in frame.valleys:
            continue
        starts = _valley_starts(frame, log, sigma_flow, *guess)
        if starts is None:
            frame.valleys[key] = ()
            continue
        jobs.append((frame, guess[0], starts))
        keys.append(key)
    for a in range(0, len(jobs), VALLEY_BATCH_FRAMES):
        batch = jobs[a:a + VALLEY_BATCH_FRAMES]
        for (frame, _, _), key, solved in zip(batch, keys[a:a + VALLEY_BATCH_FRAMES],
                                              refined_guesses_many(batch, sigma_flow,
                                                                   log.params)):
            frame.valleys[key] = tuple(_valley_kept(log, frame.j3_guess[1], solved))


#: Frames whose valley searches :func:`search_valleys_from_j3` runs together: a step's rows of
#: 32 frames' 64 solves (~14,000 rows at 220 features) stay in cache; the paper flight's 601
#: frames at once took 0.95-1.36 s, in batches of 32 0.87-0.92 s, one by one 1.56-1.59 s
#: (docs/tuning.md, "The smoother's speed", session 9).
VALLEY_BATCH_FRAMES = 32


def initial_guess(frame, log, sigma_flow, previous, first=False, warm=None):
    """(omega_body, t_cam) to start a frame from.

    ``warm``: an earlier solve of this frame (the screening's previous pass), one more
    candidate.

    Candidates: ``previous`` (the previous frame's estimate or guess), the per-frame J3 solve
    (with ``use_frame_solver``) and, on the ``first`` frame with features, the frame solved
    alone from ``previous`` (there is no previous estimate). The candidate of least robust cost
    wins: J3's FOE-plane solve can fail where the FOE is at infinity (a side-looking camera),
    the sphere does not. Then the valley search may replace it, and a winner whose median
    feature loss exceeds :data:`REFINE_MEDIAN_LOSS` is solved alone.
    """
    if not frame.ok:
        return previous  # no features to judge candidates by (nor a J3 solve)
    params = log.params
    candidates = [previous]
    if warm is not None:
        candidates.append(tuple(np.asarray(x, float) for x in warm))
    if params.use_frame_solver:
        guess = frame.j3_guess
        if guess is not None:
            candidates.append(guess)
    if first:
        candidates.append(refined_guess(frame, sigma_flow, params, *previous))
    losses = [frame_losses(frame, sigma_flow, params, w, t) for w, t in candidates]
    costs = [float(np.sum(x)) for x in losses]
    best = int(np.argmin(costs))
    omega, t = candidates[best]
    for w, t_alt in valley_candidates(frame, log, sigma_flow, omega, t):
        loss = frame_losses(frame, sigma_flow, params, w, t_alt)
        if float(np.sum(loss)) < costs[best]:
            omega, t, costs[best], losses[best] = w, t_alt, float(np.sum(loss)), loss
    if np.median(losses[best]) > REFINE_MEDIAN_LOSS:
        # no candidate explains most features: solve the frame alone from the best one
        refined = refined_guess(frame, sigma_flow, params, omega, t)
        if float(np.sum(frame_losses(frame, sigma_flow, params, *refined))) < costs[best]:
            omega, t = refined
    # Eq. 38 cannot tell t from -t. After the first frame, continuity decides (the direction
    # moves little between frames; expansion needs good rates and fails as t3 -> 0).
    if not first and np.dot(t, previous[1]) < 0:
        t = -t
    return omega, t
