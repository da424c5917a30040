"""The offline smoother on long logs: overlapping chunks, linear in the log's length.

One batch solve over a whole long log grows faster than the log: Levenberg-Marquardt runs
until its slowest stretch converges (every frame pays for the worst one), and the marginals
cost more per key as the Bayes tree grows (docs/tuning.md#long-logs). Both stages of the
smoother couple frames only over a few seconds (their random walks, the chords'
``chord_lag_s``), so :class:`ChunkedSmoother` solves chunks of ``chunk_frames`` frames with
``overlap_frames`` more on each side, and keeps each chunk's middle: the cost per frame no
longer depends on the log's length, and each frame's estimate and marginal come from a
window that holds everything that still pulls on it.

The flow noise, the feature selection and each frame's per-frame J3 solve are the whole log's,
as :class:`~vgraph.graph.estimators.SmootherEstimator` has them (:func:`prepare_log` once);
only the solves are chunked. Estimates come chunk by chunk (:meth:`ChunkedSmoother.chunks`),
so a long run can write what it has (:class:`Checkpoints`).
"""
import sys
import time
from dataclasses import replace

import numpy as np
from tqdm import tqdm

from vgraph.flow import flows_from_tracks

from .estimators import SmootherEstimator
from .parameters import GraphParameters
from .prepare import prepare_frame, prepare_log

#: Frames per chunk kept (the middle of each solve). A solve's cost per frame grows with its
#: length (22 ms at 150 frames, 44 at 600), so short solves with a short overlap are cheapest
#: (docs/tuning.md#long-logs).
CHUNK_FRAMES = 240
#: Frames solved on each side of a chunk's middle and then dropped: 2 s at 30 fps, the default
#: chord baseline (1.5 s) and more, so the kept frames have all their chords.
OVERLAP_FRAMES = 60
#: Logs longer than this many frames are smoothed in chunks by default (``vgraph estimate``,
#: :func:`vgraph.pipeline.estimate_flows`); shorter ones in one solve, where it is as fast.
CHUNKED_ABOVE_FRAMES = 900


def sub_log(log, lo, hi):
    """Frames ``lo .. hi - 1`` of a :class:`PreparedLog` as a log of their own (re-indexed from
    0; same noise, parameters and mount; each frame's cached J3 solve, initial guesses and valley
    searches shared)."""
    frames = []
    for k in range(lo, hi):
        f = log.frames[k]
        sub = replace(f, k=k - lo)
        # the per-frame solve is the frame's own: solve it once, not once per chunk holding it
        sub.__dict__["j3_guess"] = f.j3_guess
        sub.__dict__["guesses"] = f.guesses
        sub.__dict__["valleys"] = f.valleys
        frames.append(sub)
    dt = log.dt_s[lo:hi].copy()
    dt[0] = log.dt_s[0]  # the log's nominal interval (the first frame has no predecessor)
    return replace(log, frames=frames, dt_s=dt, flows=log.flows[lo:hi],
                   left_out_mask=list(log.left_out_mask[lo:hi]),
                   rate_stencils=tuple(log.rate_stencils[lo:hi]),
                   ends=(log.ends[0] and lo == 0, log.ends[1] and hi == len(log.frames)))


def chunk_bounds(n, chunk_frames, overlap_frames):
    """``(lo, a, b, hi)`` per chunk: frames ``a .. b - 1`` kept from a solve over
    ``lo .. hi - 1``; the kept ranges tile ``0 .. n - 1`` in order."""
    out = []
    for a in range(0, n, chunk_frames):
        b = min(n, a + chunk_frames)
        if n - b < chunk_frames // 2:
            b = n  # no short last chunk: its solve would cost as much for few frames
        out.append((max(0, a - overlap_frames), a, b, min(n, b + overlap_frames)))
        if b == n:
            break
    return out


class ChunkedSmoother(SmootherEstimator):
    """Offline smoother solved in overlapping chunks (see the module docstring).

    Parameters
    ----------
    chunk_frames : int, optional
        Frames kept per chunk (default :data:`CHUNK_FRAMES`).
    overlap_frames : int, optional
        Frames solved on each side of the kept ones (default :data:`OVERLAP_FRAMES`).
    params : GraphParameters, optional
    **overrides
        Fields of :class:`GraphParameters` to change.
    """

    def __init__(self, chunk_frames=None, overlap_frames=None, params=None, **overrides):
        super().__init__(params, **overrides)
        chunk_frames = CHUNK_FRAMES if chunk_frames is None else chunk_frames
        overlap_frames = OVERLAP_FRAMES if overlap_frames is None else overlap_frames
        for name, v, lo in (("chunk_frames", chunk_frames, 1),
                            ("overlap_frames", overlap_frames, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
                raise ValueError(f"{name} must be an integer >= {lo}, got {v!r}")
        self.chunk_frames, self.overlap_frames = int(chunk_frames), int(overlap_frames)

    def estimate(self, flows, camera, progress=False, checkpoint=None):
        """As :meth:`SmootherEstimator.estimate`: one FrameEstimate per flow, in order.

        ``checkpoint``: called as ``checkpoint(estimates so far)`` now and then
        (:class:`Checkpoints`), e.g. to write them.
        """
        out = []
        saver = Checkpoints(checkpoint) if checkpoint is not None else None
        for chunk in self.chunks(flows, camera, progress):
            out.extend(chunk)
            if saver is not None and len(out) < len(flows):
                saver.update(out)
        return out

    def chunks(self, flows, camera, progress=False):
        """The estimates chunk by chunk, in order (a generator: lists of FrameEstimate).

        ``progress``: True for a bar of frames on stderr, or ``progress("frames", done,
        total)`` after each chunk (and once with ``done = 0``).
        """
        log = prepare_log(flows, camera, self.params)
        bounds = chunk_bounds(len(log.frames), self.chunk_frames, self.overlap_frames)
        total = len(log.frames)
        bar = None
        if callable(progress):
            progress("frames", 0, total)
        elif progress:
            bar = tqdm(total=total, desc="frames", file=sys.stderr, leave=False)
        try:
            for lo, a, b, hi in bounds:
                est = self._solve(sub_log(log, lo, hi), a - lo, b - lo)
                if callable(progress):
                    progress("frames", b, total)
                elif bar is not None:
                    bar.update(b - a)
                yield est
        finally:
            if bar is not None:
                bar.close()

    def _solve(self, log, a, b):
        """Frames ``a .. b - 1`` of one chunk's log: the offline skeleton (track screening
        included) over all its frames, reporting only those (the overlap's own reports, e.g.
        their frame-alone checks, would be dropped)."""
        return self._run(log, False, range(a, b))


def smooth(estimator, flows, camera, progress=False, checkpoint=None):
    """``estimator`` (a :class:`SmootherEstimator`) on ``flows``, or, above
    :data:`CHUNKED_ABOVE_FRAMES` frames, a :class:`ChunkedSmoother` of its parameters (then
    ``checkpoint`` as :meth:`ChunkedSmoother.estimate`)."""
    flows = list(flows)
    if len(flows) <= CHUNKED_ABOVE_FRAMES or isinstance(estimator, ChunkedSmoother):
        return estimator.estimate(flows, camera, progress=progress)
    return ChunkedSmoother(params=estimator.params).estimate(flows, camera, progress=progress,
                                                             checkpoint=checkpoint)


def frame_count(tracks):
    """Frames in a tracks table sorted by frame (as read)."""
    frame = np.asarray(tracks["frame"])
    return int(np.count_nonzero(frame[1:] != frame[:-1])) + 1 if len(frame) else 0


def log_flows_for(log, mode="smoother", max_features=None, flow_window=3, **_):
    """The flows an estimate of ``log`` in ``mode`` needs, ``flow_window`` frames per
    derivative: a long log's (above :data:`CHUNKED_ABOVE_FRAMES` frames, ``smoother``) thinned
    block by block (:func:`thinned_flows`), any other's all of them
    (:func:`vgraph.flow.log_flows`)."""
    from vgraph.flow import log_flows

    if mode != "smoother" or frame_count(log.tracks) <= CHUNKED_ABOVE_FRAMES:
        return log_flows(log, flow_window)
    params = GraphParameters() if max_features is None else GraphParameters(
        max_features=max_features)
    return thinned_flows(log.tracks, log.camera, params, window=flow_window)


def thinned_flows(tracks, camera, params=None, block_frames=250, window=3):
    """Flows of a long log's tracks computed a block of frames at a time, each frame thinned
    as :func:`prepare_log` thins it, so the whole log's flows are never held unthinned.

    ``flows_from_tracks`` of the whole table needs a dozen arrays of its length at once; a
    block's frames with their neighbours give exactly the same flows (a difference needs only
    ``window // 2`` frames either side). :func:`prepare_log` then keeps the same features (selection
    is idempotent), so an estimator sees the same log as from ``flows_from_tracks``.

    Parameters
    ----------
    tracks : dict of str -> array, shape (N,)
        As :func:`vgraph.datasets.flightlog.read_tracks` gives them: sorted by frame.
    camera : vgraph.datasets.camera.CameraModel
    params : GraphParameters, optional
        ``min_features`` and ``max_features`` of the thinning.
    block_frames : int
        Frames per block: ``flows_from_tracks`` peaks at about 260 bytes per row (the paper
        flight's tracks), 90 MB for 250 frames of 1,400 features; the whole 10-million-row
        log at once would take 2.6 GB.
    window : {3, 7}
        Frames per derivative (:func:`vgraph.flow.flows_from_tracks`); a block is computed
        with ``window // 2`` neighbouring frames either side.

    Returns
    -------
    list of FrameFlow
        One per frame, in order.
    """
    params = GraphParameters() if params is None else params
    frame = np.asarray(tracks["frame"])
    # rows where a new frame starts (frames sorted, as the reader checks)
    starts = np.concatenate([[0], 1 + np.flatnonzero(frame[1:] != frame[:-1])]) \
        if len(frame) else np.zeros(0, dtype=int)
    ends = np.append(starts[1:], len(frame))
    n = len(starts)
    out = []
    for a in range(0, n, block_frames):
        b = min(n, a + block_frames)
        # the neighbouring frames give the differences
        lo, hi = max(0, a - window // 2), min(n, b + window // 2)
        rows = slice(int(starts[lo]), int(ends[hi - 1]))
        block = flows_from_tracks({c: np.asarray(tracks[c])[rows] for c in
                                   ("frame", "t_s", "track_id", "x_px", "y_px")}, camera,
                                  window=window)
        for k, flow in enumerate(block[a - lo:a - lo + (b - a)], start=a):
            out.append(prepare_frame(k, flow.finite(), params, camera.R_body_paper).flow)
    return out


class Checkpoints:
    """Writes a long run's estimates so far, now and then, so a kill loses little.

    ``update(estimates)`` after each chunk, with every estimate so far: calls ``write(...)``
    with them when the run has doubled since the last write or ``every_s`` seconds have passed
    (so the writes cost at most about twice one final write). ``write`` must replace its file
    atomically (:func:`vgraph.datasets.flightlog.write_estimates` does): a kill then leaves
    either the old file or a valid prefix of the estimates.
    """

    def __init__(self, write, every_s=60.0):
        self.write, self.every_s = write, float(every_s)
        self.written, self.last = 0, time.monotonic()

    def update(self, estimates):
        n = len(estimates)
        if n >= 2 * max(self.written, 1) or time.monotonic() - self.last >= self.every_s:
            self.write(estimates)
            self.written, self.last = n, time.monotonic()
