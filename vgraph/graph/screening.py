"""Tracks inconsistent with the motion over their life: found, left out, and reported.

A static point's flow satisfies Eq. 38 at every frame of its track, to the flow noise. A track
that follows something else (a moving car, a corner sliding along an edge, a mismatch) breaks it
by a little at every frame, often by less than the noise at any one frame, but consistently:
over its life its whitened residuals add up. The test is the track's sum of squared normalised
residuals ``T = sum_k (e_k / sigma)^2`` against its distribution for a static point. Central
differences share a position between the flows two frames apart (correlation -1/2), so ``T`` is
about ``1.5 chi^2`` with ``2n/3`` degrees of freedom over ``n`` frames (Satterthwaite: mean
``n``, variance ``3n``). A track beyond that distribution's ``1 - TRACK_FALSE_ALARM`` quantile
is left out of every frame. The unit is the track, not the feature: the frames where a bad track
happens to agree with the motion are not trusted either.
"""
import numpy as np

from vgraph.factors.foe_residual import foe_residual

from .chords import chord_residuals, chords_residuals
from .consistency import DISAGREEMENT_CHI2
from .initial import frame_normal_equations
from .noise import robust_sigma
from .prepare import prepare_frame

#: Chance that a static point's track is left out (a false alarm), per track: with thousands of
#: tracks a few good ones are lost, which costs nothing measurable.
TRACK_FALSE_ALARM = 1e-4
#: Normal quantile of ``1 - TRACK_FALSE_ALARM``.
_Z_FALSE_ALARM = 3.719
#: Baseline of the screening's own chords, s: short enough that most tracks span one, long
#: enough that a drift of a few px/s moves a ray by several times its noise.
SCREENING_CHORD_LAG_S = 0.25
#: ... in a causal run, s: it uses a track only once a chord has tested it and cannot undo
#: what a drifting track that passed bent, so it waits for a baseline twice as long (a drift
#: moves the ray twice as far). With 0.25 s, 40% drifting tracks on the paper flight left
#: alpha 5 deg off at 1 sigma for 2 s where the city comes back (75% within 3 sigma, seed 2;
#: 96% with 0.5 s): docs/tuning.md, "The causal screening's chords".
CAUSAL_SCREENING_CHORD_LAG_S = 0.5
#: A frame is ``contaminated`` where its left-out tracks would have moved its solution (rates
#: and direction, 5 unknowns) by more than the 0.999 quantile of chi-square(5) on the features
#: it kept: the frame's own evidence was corrupted enough to matter, and what was kept may be
#: too. (A share of the frame's features, the rule before, flagged nearly every frame of logs
#: tracked from images: docs/tuning.md, "When a frame is contaminated".)
CONTAMINATED_CHI2 = DISAGREEMENT_CHI2


def causal_screening_lag_s(window_s):
    """Baseline of a causal run's screening chords, s, for a window of ``window_s`` s:
    :data:`CAUSAL_SCREENING_CHORD_LAG_S`, shortened to half the window (the chord's frames
    must still be in it), never below :data:`SCREENING_CHORD_LAG_S`."""
    return min(CAUSAL_SCREENING_CHORD_LAG_S, max(SCREENING_CHORD_LAG_S, 0.5 * float(window_s)))


def chi2_quantile(dof, z=_Z_FALSE_ALARM):
    """Wilson-Hilferty approximation of the chi-square quantile at normal quantile ``z``.

    Parameters
    ----------
    dof : array
        Degrees of freedom, > 0.
    z : float
        Normal quantile (3.719: the 1 - 1e-4 quantile).

    Returns
    -------
    array
        Same shape as ``dof``; within 1% of the exact quantile for ``dof >= 30`` and above it
        by at most 8% (conservative: fewer tracks left out) down to ``dof = 1``.
    """
    h = np.asarray(dof, dtype=float)
    c = 2.0 / (9.0 * h)
    return h * (1.0 - c + z * np.sqrt(c)) ** 3


def whitened_residuals(f, R_body_paper, omega_body, t_cam, sigma_flow):
    """Normalised Eq. 38 residuals of a flow's features at (omega_body, t_cam), shape (N,).

    ``f``: a FrameFlow; ``sigma_flow``: the flow noise, 1/s (the whitened residual's sigma).
    """
    R = R_body_paper
    e = foe_residual(f.mu, f.nu, f.mu_dot, f.nu_dot, R.T @ np.asarray(omega_body, float),
                     np.asarray(t_cam, float), whiten=True)
    return e / sigma_flow


class TrackLedger:
    """Each track's evidence so far: its sum of squared normalised residuals and frame count.

    Fed frame by frame (causal) or with every frame at once (offline); :meth:`inconsistent`
    tells which tracks are beyond a static point's distribution.
    """

    def __init__(self):
        self.slot = {}  # track id -> index into the arrays
        self.sum_sq = np.zeros(1024)
        self.count = np.zeros(1024, dtype=np.int64)

    def _slots(self, track_ids, grow):
        """Each id's slot (-1 where unseen and not ``grow``); with ``grow`` an unseen id gets
        the next free slot in order of first appearance (as ``dict.setdefault`` id by id).
        The dictionary is consulted once per distinct id, not per row: the offline screening
        adds every frame's ~10^5 rows in one call."""
        ids = np.asarray(track_ids)
        unique, first, inverse = np.unique(ids, return_index=True, return_inverse=True)
        known = np.array([self.slot.get(i, -1) for i in unique.tolist()], dtype=np.int64)
        if grow:
            new = np.flatnonzero(known < 0)
            new = new[np.argsort(first[new], kind="stable")]  # in order of first appearance
            known[new] = len(self.slot) + np.arange(len(new))
            self.slot.update(zip(unique[new].tolist(), known[new].tolist()))
        slots = known[inverse.reshape(-1)]
        if not grow:
            return slots
        if len(self.slot) > len(self.count):
            size = 2 * len(self.slot)
            self.sum_sq = np.concatenate([self.sum_sq, np.zeros(size - len(self.sum_sq))])
            self.count = np.concatenate([self.count, np.zeros(size - len(self.count), np.int64)])
        return slots

    def add(self, track_ids, z):
        """Add one frame's normalised residuals ``z`` (N,) of tracks ``track_ids`` (N,)
        (each id at most once); non-finite residuals are no evidence."""
        z = np.asarray(z, dtype=float)
        ok = np.isfinite(z)
        slots = self._slots(np.asarray(track_ids)[ok], grow=True)
        np.add.at(self.sum_sq, slots, z[ok] ** 2)
        np.add.at(self.count, slots, 1)

    def add_chord(self, chord, flows):
        """Add the coplanarity residuals of every track seen at both ends of ``chord``
        (``flows``: every frame's FrameFlow, by index)."""
        ids, z = chord_residuals(chord, flows[chord.i], flows[chord.j])
        if len(z):
            # a chord solved wrong (its residuals all large) must not condemn its tracks
            self.add(ids, z / max(1.0, robust_sigma([z], len(z))))

    def inconsistent(self, ids=None):
        """Set of track ids whose evidence is beyond a static point's (see the module notes).

        ``ids``: the tracks to test (array of int); default every track seen.
        """
        if ids is None:
            ids = np.fromiter(self.slot.keys(), dtype=np.int64, count=len(self.slot))
            slots = np.fromiter(self.slot.values(), dtype=np.int64, count=len(self.slot))
        else:
            ids = np.asarray(ids, dtype=np.int64)
            slots = self._slots(ids, grow=False)
            ids, slots = ids[slots >= 0], slots[slots >= 0]
        if len(ids) == 0:
            return set()
        n = self.count[slots].astype(float)
        bad = self.sum_sq[slots] / 1.5 > chi2_quantile(2.0 * n / 3.0)
        return set(ids[bad].tolist())

def inconsistent_tracks(log, rates, chords=()):
    """Set of the track ids of ``log`` inconsistent with the motion over their life.

    Two tests, each at :data:`TRACK_FALSE_ALARM`: the track's flows against stage one's
    ``rates`` (Eq. 38 per frame), and its rays against the ``chords`` between frames (the
    coplanarity over the long baseline, which sees a drift of a few px/s that a frame's flow
    noise hides).

    Parameters
    ----------
    log : vgraph.graph.prepare.PreparedLog
        Every finite feature of every frame is tested (``log.flows``), not only those the
        frame kept: a track left out of one frame by the thinning may be kept in the next.
    rates : list of (omega_body, t_cam or None, covariance)
        Per frame, as :meth:`vgraph.graph.estimators.TwoStageRun.rates_of` gives them.
    chords : iterable of vgraph.graph.chords.Chord
    """
    flow_ledger, chord_ledger = TrackLedger(), TrackLedger()
    frames = [(flow.track_id, whitened_residuals(flow, log.R_body_paper, omega, t_cam,
                                                 log.sigma_flow * log.noise_scale(k)))
              for k, (flow, (omega, t_cam, _)) in enumerate(zip(log.flows, rates))
              # the log's end frames have one-sided differences, off by dt / 2 times the
              # image acceleration: a model error, not the track's
              if t_cam is not None and len(flow) and 0 < k < len(log.flows) - 1]
    if frames:
        # Where the model's own error exceeds the noise (noise-free flow), the residuals'
        # robust scale is the unit, not sigma; a fast-turning track's own truncation error
        # is added to its sigma.
        z_all = [z for _, z in frames]
        scale = max(1.0, robust_sigma(z_all, sum(len(z) for z in z_all)))
        ids_t, factor = truncation_factors(log.flows, log.sigma_flow)
        # every frame's residuals in one add (np.add.at sums them in the same order)
        ids = np.concatenate([ids for ids, _ in frames])
        at = np.minimum(np.searchsorted(ids_t, ids), len(factor) - 1)
        flow_ledger.add(ids, np.concatenate(z_all) / scale * factor[at])
    # as TrackLedger.add_chord per chord, the chords' residuals computed together
    pieces = [(ids, z / max(1.0, robust_sigma([z], len(z))))
              for ids, z in chords_residuals(chords, log.flows) if len(z)]
    if pieces:
        chord_ledger.add(np.concatenate([ids for ids, _ in pieces]),
                         np.concatenate([z for _, z in pieces]))
    return flow_ledger.inconsistent() | chord_ledger.inconsistent()


def untouched_frames(log, changed):
    """Per frame of ``log``, whether none of its features is of a track in ``changed`` (a set
    of ids: those the screening's next pass leaves out or takes back), list of bool."""
    ids = np.fromiter(changed, dtype=np.int64, count=len(changed))
    return [not np.isin(flow.track_id, ids).any() for flow in log.flows]


def truncation_factors(flows, sigma_flow):
    """Per track, the share of its flow sigma that is noise once its truncation error is added.

    A central difference misses ``dt^2 / 6`` times the track's third derivative; the flows'
    second differences measure it (``|d2 flow|^2`` has ``5 sigma^2`` of noise per axis, the
    flows two frames apart sharing a position), so a track that turns fast (a near point) is
    not taken for a drifting one. Parameters: ``flows`` (every frame's FrameFlow, one per frame
    in order), ``sigma_flow`` (1/s).

    Returns
    -------
    track_id : array, shape (M,), sorted
    factor : array, shape (M,)
        ``sigma / sqrt(sigma^2 + truncation^2)``, in (0, 1]; 1 for tracks of fewer than three
        consecutive flows.
    """
    k = np.concatenate([np.full(len(f), i) for i, f in enumerate(flows)]) if flows else []
    tid = np.concatenate([f.track_id for f in flows]) if flows else np.zeros(0, np.int64)
    ids = np.unique(tid)
    factor = np.ones(len(ids))
    if len(tid) < 3:
        return ids, factor
    v = np.column_stack([np.concatenate([f.mu_dot for f in flows]),
                         np.concatenate([f.nu_dot for f in flows])])
    order = np.lexsort((k, tid))
    tid, k, v = tid[order], np.asarray(k)[order], v[order]
    triple = (tid[2:] == tid[:-2]) & (k[2:] == k[:-2] + 2) & (k[1:-1] == k[:-2] + 1)
    j = np.flatnonzero(triple) + 1
    d2 = np.sum((v[j + 1] - 2.0 * v[j] + v[j - 1]) ** 2, axis=1)
    ok = np.isfinite(d2)
    at = np.searchsorted(ids, tid[j[ok]])
    sums = np.bincount(at, weights=d2[ok], minlength=len(ids))
    counts = np.bincount(at, minlength=len(ids))
    mean = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    trunc_var = np.maximum(mean - 10.0 * sigma_flow ** 2, 0.0) / 36.0
    return ids, sigma_flow / np.sqrt(sigma_flow ** 2 + trunc_var)


def contamination_shift(log, k, omega_body, t_cam, sigma_flow):
    """How far frame ``k``'s left-out features would have moved its solution, as a chi-square
    on the features it kept (0 where it left none out).

    One Gauss-Newton step of the frame alone (stage one's robust cost, rates and direction)
    from (omega_body, t_cam) with the kept features, and one with the left-out ones added
    (weighted by the share of the screened features the thinning kept, as the frame would have
    thinned them); the chi-square is the kept features' cost between the two steps' ends,
    ``d^T H_kept d``. A left-out track that drifts slowly (a KLT patch deforming) barely moves
    a frame; a fast drift or a mismatch does.

    Parameters
    ----------
    log : vgraph.graph.prepare.PreparedLog
    k : int
    omega_body : array, shape (3,), body axes, rad/s
    t_cam : array, shape (3,) or None
        Stage one's direction, paper camera axes (None: no direction, 0 returned).
    sigma_flow : float
        Flow noise, 1/s.
    """
    mask = log.left_out_mask[k] if k < len(log.left_out_mask) else None
    frame = log.frames[k]
    if mask is None or t_cam is None or not frame.ok:
        return 0.0
    flow = log.flows[k]
    pool = len(flow) - int(mask.sum())
    weight = len(frame.flow) / pool if pool > 0 else 1.0
    args = (log.R_body_paper, sigma_flow * log.noise_scale(k), log.params, omega_body, t_cam)
    H_kept, g_kept = frame_normal_equations(frame.flow, *args)
    H_out, g_out = frame_normal_equations(flow.subset(mask), *args)
    step_kept = np.linalg.lstsq(H_kept, -g_kept, rcond=None)[0]
    step_all = np.linalg.lstsq(H_kept + weight * H_out, -(g_kept + weight * g_out),
                               rcond=None)[0]
    d = step_all - step_kept
    return float(d @ H_kept @ d)


def contaminated(log, k, omega_body, t_cam, sigma_flow):
    """Whether frame ``k``'s left-out tracks would have moved its solution by more than
    :data:`CONTAMINATED_CHI2` on its own kept evidence (:func:`contamination_shift`)."""
    return contamination_shift(log, k, omega_body, t_cam, sigma_flow) > CONTAMINATED_CHI2


class CausalScreening:
    """The screening of a causal run: each track tested on what has arrived.

    Per frame: :meth:`screen` leaves the tracks found so far out of the frame before it is
    added; :meth:`record` adds the frame's residuals at its estimate (and the chords ending at
    it) to the ledgers and tests the frame's tracks. A track found stays out. Both stages take
    only tracks that have passed a chord's test (:meth:`admitted`, :meth:`tested`; the run's
    screening chords span :func:`causal_screening_lag_s`): a drifting track is found a few
    frames after it appears (with 0.25 s chords and 20% drifting tracks on the paper flight,
    a median 4, 90% within 13), and until then it would bend the rates, and its fake parallax
    alpha and beta.
    """

    def __init__(self, log):
        self.log = log
        self.flow_ledger, self.chord_ledger = TrackLedger(), TrackLedger()
        self.rejected = set()

    def tested(self, track_ids):
        """Mask of ``track_ids`` (N,) tested against a chord and not left out, shape (N,); or,
        before any chord has been measured (the log's first frames, tracks too short for any
        chord), those not left out.

        Untested tracks stay out even where most of a frame's are new (a new stretch of scene
        coming into view): there, on the paper flight with 20% drifting tracks, the fallback
        to untested tracks made the drifting ones 15 of a frame's 16 parallax features."""
        seen, ids = self.chord_ledger.slot, np.asarray(track_ids).tolist()
        kept = np.array([i not in self.rejected for i in ids], dtype=bool)
        if not seen:
            return kept
        return kept & np.array([i in seen for i in ids], dtype=bool)

    def screen(self, k):
        """Replace frame ``k`` of the log by itself without the tracks found so far, and
        without those still on probation where enough have passed (:meth:`admitted`)."""
        log = self.log
        ids = log.flows[k].track_id
        if not len(ids):
            return
        bad = self._rejected_mask(ids)
        use = self.admitted(ids, bad)
        if not use.all():
            log.frames[k] = prepare_frame(k, log.flows[k].subset(use), log.params,
                                          log.R_body_paper)
        log.left_out_mask[k] = bad if bad.any() else None

    def _rejected_mask(self, ids):
        if not self.rejected:
            return np.zeros(len(ids), dtype=bool)
        return np.isin(ids, np.fromiter(self.rejected, dtype=np.int64, count=len(self.rejected)))

    def admitted(self, track_ids, rejected):
        """Mask of the tracks stage one may use at a frame, shape (N,).

        ``track_ids`` (N,) the frame's tracks, ``rejected`` (N,) bool: those left out. A new
        track is on probation until it has been tested against a chord (it is still tested
        against the flow and the chords meanwhile, at estimates it did not pull): the tracks
        tested and not left out, where at least ``min_features`` are; otherwise (the log's
        first frames, a scene all new) every track not left out.
        """
        kept = ~np.asarray(rejected, dtype=bool)
        seen = self.chord_ledger.slot
        if not seen:
            return kept
        tested = kept & np.array([i in seen for i in np.asarray(track_ids).tolist()],
                                 dtype=bool)
        return tested if tested.sum() >= self.log.params.min_features else kept

    def record(self, k, omega_body, t_cam, sigma_flow, chords=()):
        """Add frame ``k``'s evidence at its estimate; ``chords``: those ending at ``k`` (None
        entries skipped)."""
        flow = self.log.flows[k]
        if t_cam is None or not len(flow) or k == 0:  # frame 0: one-sided differences
            return
        self.flow_ledger.add(flow.track_id, whitened_residuals(
            flow, self.log.R_body_paper, omega_body, t_cam, sigma_flow * self.log.noise_scale(k)))
        for chord in chords:
            if chord is not None:
                self.chord_ledger.add_chord(chord, self.log.flows)
        self.rejected |= (self.flow_ledger.inconsistent(flow.track_id)
                          | self.chord_ledger.inconsistent(flow.track_id))
