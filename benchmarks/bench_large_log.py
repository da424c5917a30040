"""End to end on a large log, as a user runs it: read, flow, default ``smoother``, write.

The core issue's budget: the default ``smoother`` finishes a 300-frame log with 2000 features
per frame in under 30 s. This builds such a log once (synthetic, 0.5 px uniform noise, slow
gentle motion so most tracks live through the log), writes it, then times each stage of
``vgraph estimate LOG`` (library calls, no subprocess) with ``time.perf_counter``; one run.

Usage: ``python benchmarks/bench_large_log.py [--frames 300 --features 2000 --dir DIR]``
"""
import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from vgraph.datasets import flightlog
from vgraph.datasets.synthetic import make_synthetic_log
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.pipeline import estimate_flows
from vgraph.results import estimates_to_columns


def gentle_omega(t):
    return np.array([0.2 * np.sin(0.5 * t), 0.05 + 0.05 * np.sin(0.3 * t), 0.03])


def gentle_velocity(t):
    # slow enough (300 m over the log) that the scene, 60-600 m deep, stays near all along
    return np.array([30.0, 1.0, 2.0])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--features", type=int, default=2000)
    ap.add_argument("--dir", help="where to write the log (default: a temporary directory)")
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        directory = Path(args.dir or tmp) / "large_log"
        t0 = time.perf_counter()
        log = make_synthetic_log(n_frames=args.frames, n_points=args.features, noise_px=0.5,
                                 omega_body=gentle_omega, velocity_body=gentle_velocity,
                                 depth_range_m=(60.0, 600.0), seed=1)
        flightlog.write_log(directory, log)
        n_rows = len(log.tracks["frame"])
        print(f"log: {args.frames} frames, {n_rows / args.frames:.0f} features/frame "
              f"({n_rows} rows), built in {time.perf_counter() - t0:.1f} s")

        stages = {}
        t = time.perf_counter()
        log = flightlog.read_log(directory)
        stages["read log"] = time.perf_counter() - t
        t = time.perf_counter()
        flows = log_flows(log)
        stages["flow from tracks"] = time.perf_counter() - t
        t = time.perf_counter()
        est = estimate_flows(flows, log.camera, mode="smoother")
        stages["smoother (default)"] = time.perf_counter() - t
        t = time.perf_counter()
        table = estimates_to_columns(est)
        flightlog.write_estimates(directory / "estimates.csv", table)
        stages["write estimates"] = time.perf_counter() - t
    for name, s in stages.items():
        print(f"{name:22s} {s:7.2f} s")
    print(f"{'total':22s} {sum(stages.values()):7.2f} s   (budget 30 s)")
    err = evaluate(table, log.truth)
    print("RMS error: " + ", ".join(
        f"{q} {np.rad2deg(err[q]['rms']):.3f} {'deg/s' if q in 'pqr' else 'deg'}"
        for q in ("p", "q", "r", "alpha", "beta")))


if __name__ == "__main__":
    main()
