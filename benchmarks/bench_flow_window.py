"""The flow derivative's window: 3-point central differences against a cubic fitted to 7 frames.

For each scenario and seed, the noisy log (``--noise`` px uniform) is estimated with flows of
each ``--windows`` (:func:`vgraph.flow.flows_from_tracks`, ``window``), and so is every log
directory given by ``--logs`` (e.g. flights rendered and tracked from images, or decoded from
a video: ``python benchmarks/bench_video.py --dir DIR`` leaves ``DIR/pngtracked`` and
``DIR/mp4log``). Per run it prints the RMS errors (p, q, r deg/s; alpha, beta deg), the share
of errors within 3 sigma and the CPU seconds; per log, the ratio of each RMS to the first
window's, and at the end the median ratio per quantity over every log.

Usage::

    python benchmarks/bench_flow_window.py [--scenarios paper,low-slow,cruise] [--seeds 1,2]
        [--noise 0.5] [--estimators smoother] [--windows 3,7] [--logs DIR,DIR]
"""
import argparse
import sys
import time

import numpy as np

from vgraph.argtypes import number_list
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.pipeline import estimate_flows
from vgraph.results import estimates_to_columns

QUANTITIES = ("p", "q", "r", "alpha", "beta")
#: Estimator label -> estimate_flows keyword arguments.
ESTIMATORS = {"smoother": dict(mode="smoother"), "fixed-lag": dict(mode="fixed-lag", lag_s=2.0),
              "isam2": dict(mode="isam2"), "j3": dict(mode="frame", method="j3")}


def run(log, window, kwargs):
    """(RMS (5,) in deg/s and deg, within-3-sigma shares (5,), CPU s) of one estimate."""
    start = time.process_time()
    flows = log_flows(log, window)
    cols = estimates_to_columns(estimate_flows(flows, log.camera, **kwargs))
    cpu = time.process_time() - start
    ev = evaluate(cols, log.truth)
    return (np.rad2deg([ev[q]["rms"] for q in QUANTITIES]),
            np.array([ev[q]["within_3sigma"] for q in QUANTITIES]), cpu)


def logs(args):
    """``(name, FlightLog)`` of every scenario x seed, then of every ``--logs`` directory."""
    from vgraph.datasets.flightlog import read_log
    from vgraph.datasets.simulate import simulate_logs

    for scenario in filter(None, args.scenarios.split(",")):
        for seed in args.seeds:
            _, (log,) = simulate_logs(scenario, (args.noise,), noise="uniform", seed=seed)
            yield f"{scenario} s{seed}", log
    for path in filter(None, args.logs.split(",")):
        yield path, read_log(path)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper,low-slow,cruise")
    ap.add_argument("--seeds", type=number_list(int), default=[1, 2])
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--estimators", default="smoother")
    ap.add_argument("--windows", type=number_list(int), default=[3, 7])
    ap.add_argument("--logs", default="", help="log directories with truth, comma-separated")
    args = ap.parse_args(argv)
    print("RMS: rates deg/s, angles deg")
    print(f"{'log':28s} {'estimator':10s} {'window':>6s} "
          + " ".join(f"{q:>6s}" for q in QUANTITIES) + "  in3sigma(p q r a b)   CPU s  ratio")
    ratios = {}
    for name, log in logs(args):
        for est in args.estimators.split(","):
            first = None
            for window in args.windows:
                rms, within, cpu = run(log, window, ESTIMATORS[est])
                ratio = "" if first is None else " ".join(f"{r:.2f}" for r in rms / first)
                if first is None:
                    first = rms
                else:
                    ratios.setdefault((est, window), []).append(rms / first)
                print(f"{name:28s} {est:10s} {window:6d} " + " ".join(f"{x:6.3f}" for x in rms)
                      + "  " + " ".join(f"{w:.2f}" for w in within) + f"  {cpu:6.1f}  {ratio}",
                      flush=True)
    for (est, window), r in sorted(ratios.items()):
        print(f"median ratio to window {args.windows[0]}, {est}, window {window}, over "
              f"{len(r)} logs: " + " ".join(f"{q} {m:.2f}" for q, m in
                                             zip(QUANTITIES, np.median(r, axis=0))))
    return 0


if __name__ == "__main__":
    sys.exit(main())
