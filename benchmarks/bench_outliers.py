"""Bad tracks: the estimators on a log with drifting tracks and gross mismatches, against clean.

For each scenario and seed, the noisy log (``--noise`` px uniform) is contaminated
(:mod:`vgraph.datasets.contamination`):

* ``drift5``, ``drift20``, ``drift40``: that share of the tracks drift steadily at 10-50 px/s;
* ``gross0``: one observation of a track at the first frame moved 390 px;
* ``gross1e7``: one ``x_px`` of a mid-log observation set to 1e7.

Each estimator runs on the clean and on every contaminated log. Per run it prints the RMS errors
(p, q, r deg/s; alpha, beta deg), the share of errors within 3 sigma, the frames per status and
the CPU seconds; then, per contaminated run, the ratio of each RMS to the clean run's against the
issue's target (5%: 1.2x, 20%: 1.5x, 40%: 2x or flagged ``contaminated``; a gross observation:
no frame's estimate moves by more than 3 sigma and alpha never flips) and, for every
contaminated run, the issue's "at least 90% of errors within 3 sigma" on every quantity
(:data:`WITHIN_3SIGMA_TARGET`), and PASS or FAIL.

Usage::

    python benchmarks/bench_outliers.py [--scenarios paper] [--seeds 1] [--noise 0.5]
        [--estimators smoother,fixed-lag,j3] [--variants clean,drift5,drift20,drift40,gross0,gross1e7]
"""
import argparse
import sys
import time

import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.contamination import drift_tracks, gross_observations
from vgraph.datasets.flightlog import FlightLog
from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.pipeline import estimate_flows
from vgraph.results import Status, estimates_to_columns

QUANTITIES = ("p", "q", "r", "alpha", "beta")
#: Variant -> the RMS ratio to the clean run it must stay within.
RATIO_TARGETS = {"drift5": 1.2, "drift20": 1.5, "drift40": 2.0}
#: Least share of each quantity's errors within 3 sigma, under every contamination.
WITHIN_3SIGMA_TARGET = 0.90
#: Estimator label -> estimate_flows keyword arguments.
ESTIMATORS = {"smoother": dict(mode="smoother"), "fixed-lag": dict(mode="fixed-lag", lag_s=2.0),
              "isam2": dict(mode="isam2"), "j3": dict(mode="frame", method="j3")}


def contaminated_tracks(log, variant, seed):
    """The log's tracks with ``variant``'s contamination (see the module notes)."""
    tracks, cam = log.tracks, log.camera
    if variant == "clean":
        return tracks
    if variant.startswith("drift"):
        return drift_tracks(tracks, float(variant[5:]) / 100.0, seed=seed,
                            image_size=(cam.width, cam.height))[0]
    frame, tid = tracks["frame"], tracks["track_id"]
    if variant == "gross0":
        f0 = frame.min()
        ids = [i for i in np.unique(tid[frame == f0]) if np.sum((tid == i) & (frame <= f0 + 3)) == 4]
        rows = np.flatnonzero((frame == f0) & (tid == ids[len(ids) // 2]))
        return gross_observations(tracks, 1, offset_px=(390.0, 390.0), rows=rows, seed=seed)[0]
    if variant == "gross1e7":
        out = {c: np.array(v, copy=True) for c, v in tracks.items()}
        out["x_px"] = out["x_px"].astype(float)
        out["x_px"][len(frame) // 2] = 1e7
        return out
    raise ValueError(f"unknown variant {variant!r}")


def run(log, tracks, kwargs):
    """(columns, evaluation, CPU s) of one estimator on ``tracks``."""
    flows = log_flows(FlightLog(None, log.camera, tracks, log.truth))
    start = time.process_time()
    est = estimate_flows(flows, log.camera, **kwargs)
    cpu = time.process_time() - start
    cols = estimates_to_columns(est)
    return cols, evaluate(cols, log.truth), cpu


def gross_check(cols, clean_cols):
    """(largest |change| / sigma over every frame and quantity, alpha flipped) of a run with one
    gross observation against the clean run."""
    worst, flipped = 0.0, False
    for q in QUANTITIES:
        col = f"{q}_rad_s" if q in "pqr" else f"{q}_rad"
        a, b, s = cols[col], clean_cols[col], clean_cols[f"sigma_{col}"]
        both = np.isfinite(a) & np.isfinite(b) & (s > 0)
        d = np.abs(a[both] - b[both])
        if q in ("alpha", "beta"):
            d = np.abs((d + np.pi) % (2 * np.pi) - np.pi)
            flipped |= bool(q == "alpha" and np.any(d > np.pi / 2))
        if len(d):
            worst = max(worst, float(np.max(d / s[both])))
    return worst, flipped


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper")
    ap.add_argument("--seeds", type=number_list(int), default=[1])
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--estimators", default="smoother,fixed-lag,j3")
    ap.add_argument("--variants", default="clean,drift5,drift20,drift40,gross0,gross1e7")
    args = ap.parse_args(argv)
    variants = args.variants.split(",")
    if "clean" not in variants:
        variants = ["clean"] + variants
    head = (f"{'log':8s} {'seed':>4s} {'estimator':10s} {'variant':9s} "
            + " ".join(f"{q:>6s}" for q in QUANTITIES) + "  in3sigma(p q r a b)  "
            + f"{'CPU s':>6s}  statuses / verdict")
    print("RMS: rates deg/s, angles deg")
    print(head)
    for scenario in args.scenarios.split(","):
        for seed in args.seeds:
            _, (log,) = simulate_logs(scenario, (args.noise,), noise="uniform", seed=seed)
            for name in args.estimators.split(","):
                clean = None
                for variant in variants:
                    cols, ev, cpu = run(log, contaminated_tracks(log, variant, seed),
                                        ESTIMATORS[name])
                    rms = np.rad2deg([ev[q]["rms"] for q in QUANTITIES])
                    within = [ev[q]["within_3sigma"] for q in QUANTITIES]
                    statuses = {}
                    for s in cols["status"]:
                        statuses[str(s)] = statuses.get(str(s), 0) + 1
                    verdict = ""
                    if variant == "clean":
                        clean = (cols, rms)
                    elif variant in RATIO_TARGETS:
                        ratio = rms / clean[1]
                        flagged = statuses.get(Status.CONTAMINATED, 0) >= 0.5 * len(cols["t_s"])
                        ok = bool(np.all(ratio <= RATIO_TARGETS[variant])) or (
                            variant == "drift40" and flagged)
                        verdict = (f"ratio {' '.join(f'{r:.2f}' for r in ratio)} (target "
                                   f"{RATIO_TARGETS[variant]}x) {'PASS' if ok else 'FAIL'}")
                    else:
                        worst, flipped = gross_check(cols, clean[0])
                        ok = worst <= 3.0 and not flipped
                        verdict = (f"max |change|/sigma {worst:.2f}, alpha flipped {flipped} "
                                   f"{'PASS' if ok else 'FAIL'}")
                    if variant != "clean":
                        honest = min(within) >= WITHIN_3SIGMA_TARGET
                        verdict += (f"; within 3 sigma min {min(within):.2f} (target "
                                    f"{WITHIN_3SIGMA_TARGET:.2f}) {'PASS' if honest else 'FAIL'}")
                    print(f"{scenario:8s} {seed:4d} {name:10s} {variant:9s} "
                          + " ".join(f"{x:6.3f}" for x in rms) + "  "
                          + " ".join(f"{w:.2f}" for w in within)
                          + f"  {cpu:6.1f}  "
                          + ", ".join(f"{n} {s}" for s, n in sorted(statuses.items()))
                          + (f"  {verdict}" if verdict else ""), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
