"""What the chords' directions add to stage one: the slow, noise-driven q and r error.

For each scenario and seed (the smoother, pixel noise uniform): stage one without the
chords' rotations or directions (``none``; stage two keeps its chords), with their rotations
alone (``rotations``: the default), with their directions alone (``directions``) and with both
(``both``: one joint factor per chord). Prints per run the RMS errors (p, q, r deg/s; alpha,
beta deg), the RMS of the 31-frame moving average of the q and r errors (their slow part),
RMS(error / sigma) of q and r, the RMS of stage one's direction error (deg, body y and z
components: the FOE against the flown velocity) and the CPU seconds.

Usage::

    python benchmarks/bench_chord_directions.py [--scenarios cruise,paper,low-slow]
        [--seeds 1,2,3] [--noise 0.5] [--configs none,rotations,directions,both]
"""
import argparse
import time

import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.simulate import simulate_logs
from vgraph.flow import log_flows
from vgraph.graph import estimators
from vgraph.graph.chunked import ChunkedSmoother, smooth
from vgraph.pipeline import make_estimator
from vgraph.results import estimates_to_columns

CONFIGS = {"none": dict(chord_rotations=False, chord_directions=False),
           "rotations": dict(chord_rotations=True, chord_directions=False),
           "directions": dict(chord_rotations=False, chord_directions=True),
           "both": dict(chord_rotations=True, chord_directions=True)}
#: Frames of the moving average that separates the slow part of an error (about 1 s at 30 fps).
SLOW_FRAMES = 31


def stage_one_directions(flows, camera, overrides):
    """(estimates, stage one's direction per frame (K, 3) or NaN, R_body_paper, CPU s): the
    smoother's run, with the directions of its last stage-one pass recorded (chunk by chunk)."""
    last, kept = {}, []
    rates_of, solve = estimators.GraphEstimator._rates, ChunkedSmoother._solve

    def _rates(self, *args, **kwargs):
        run, rates = rates_of(self, *args, **kwargs)
        last["rates"], last["R"] = rates, run.log.R_body_paper
        return run, rates

    def _solve(self, log, a, b):
        out = solve(self, log, a, b)
        kept.extend(last["rates"][a:b])
        return out

    estimators.GraphEstimator._rates, ChunkedSmoother._solve = _rates, _solve
    try:
        t0 = time.process_time()
        est = smooth(make_estimator("smoother", **overrides), flows, camera)
        cpu = time.process_time() - t0
    finally:
        estimators.GraphEstimator._rates, ChunkedSmoother._solve = rates_of, solve
    rates = kept or last["rates"]
    t = np.array([np.full(3, np.nan) if r[1] is None else r[1] for r in rates])
    return est, t, last["R"], cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="cruise,paper,low-slow")
    ap.add_argument("--seeds", type=number_list(int), default=[1, 2, 3])
    ap.add_argument("--noise", type=float, default=0.5)
    ap.add_argument("--configs", default="rotations,directions,both")
    args = ap.parse_args(argv)
    configs = args.configs.split(",")
    print("scenario seed config | RMS p q r deg/s | alpha beta deg | slow q r deg/s | "
          "z_rms q r | stage one's direction y z deg | CPU s")
    box = np.ones(SLOW_FRAMES) / SLOW_FRAMES
    for scenario in args.scenarios.split(","):
        for seed in args.seeds:
            _, (log,) = simulate_logs(scenario, (args.noise,), noise="uniform", seed=seed)
            flows = log_flows(log)
            for name in configs:
                est, t_cam, R, cpu = stage_one_directions(flows, log.camera, CONFIGS[name])
                c = estimates_to_columns(est)
                ts = c["t_s"]
                truth = {k: np.interp(ts, log.truth["t_s"], log.truth[k]) for k in log.truth}
                e = {ax: c[f"{ax}_rad_s"] - truth[f"{ax}_rad_s"] for ax in "pqr"}
                z = {ax: e[ax] / c[f"sigma_{ax}_rad_s"] for ax in "qr"}
                ang = {a: c[f"{a}_rad"] - truth[f"{a}_rad"] for a in ("alpha", "beta")}
                v = np.column_stack([truth["u_m_s"], truth["v_m_s"], truth["w_m_s"]])
                d = t_cam @ R.T - v / np.linalg.norm(v, axis=1, keepdims=True)  # body axes
                rms = lambda x: np.sqrt(np.nanmean(np.square(x)))  # noqa: E731
                deg = np.rad2deg
                print(f"{scenario} {seed} {name} | "
                      + " ".join(f"{deg(rms(e[ax])):.3f}" for ax in "pqr") + " | "
                      + " ".join(f"{deg(rms(ang[a])):.3f}" for a in ("alpha", "beta")) + " | "
                      + " ".join(f"{deg(rms(np.convolve(e[ax], box, mode='same'))):.3f}"
                                 for ax in "qr") + " | "
                      + " ".join(f"{rms(z[ax]):.2f}" for ax in "qr") + " | "
                      + f"{deg(rms(d[:, 1])):.2f} {deg(rms(d[:, 2])):.2f} | {cpu:.1f}",
                      flush=True)


if __name__ == "__main__":
    main()
