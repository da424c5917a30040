"""What the chords' relative rotations add to stage one (attitude keys in the rate graph).

For each scenario, seed and estimator: the graph with ``chord_rotations`` off and on. Prints,
per run, the RMS errors (p, q, r deg/s; alpha, beta deg), RMS(error/sigma) and the share within
3 sigma of each quantity, the frames that report angles, and the CPU seconds.

Usage::

    python benchmarks/bench_attitude.py [--scenarios paper,cruise,low-slow] [--seeds 1,2,3]
        [--noise 0.5] [--estimators smoother]
"""
import argparse
import sys
import time

import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import QUANTITIES, evaluate
from vgraph.flow import log_flows
from vgraph.graph import ESTIMATORS
from vgraph.results import estimates_to_columns


def run(estimator, rotations, flows, log):
    """(evaluate's result, CPU s) of one estimator on one log."""
    t0 = time.process_time()
    est = ESTIMATORS[estimator](chord_rotations=rotations).estimate(flows, log.camera)
    cpu = time.process_time() - t0
    return evaluate(estimates_to_columns(est), log.truth), cpu


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper,cruise,low-slow")
    ap.add_argument("--seeds", type=number_list(int), default=[1, 2, 3])
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--estimators", default="smoother")
    args = ap.parse_args(argv)
    print("scenario seed estimator rotations | RMS p q r deg/s | alpha beta deg | "
          "z_rms p q r alpha beta | within 3 sigma % | angle frames | CPU s")
    for scenario in args.scenarios.split(","):
        for seed in args.seeds:
            _, (log,) = simulate_logs(scenario, (args.noise,), noise="uniform", seed=seed)
            flows = log_flows(log)
            for estimator in args.estimators.split(","):
                for rotations in (False, True):
                    ev, cpu = run(estimator, rotations, flows, log)
                    rms = [np.rad2deg(ev[q]["rms"]) for q in QUANTITIES]
                    z = [ev[q]["z_rms"] for q in QUANTITIES]
                    w3 = [100 * ev[q]["within_3sigma"] for q in QUANTITIES]
                    print(f"{scenario} {seed} {estimator} {'on' if rotations else 'off'} | "
                          f"{rms[0]:.3f} {rms[1]:.3f} {rms[2]:.3f} | {rms[3]:.2f} {rms[4]:.2f} | "
                          + " ".join(f"{x:.2f}" for x in z) + " | "
                          + " ".join(f"{x:.0f}" for x in w3)
                          + f" | {ev['alpha']['n']}/{ev['n_frames']} | {cpu:.1f}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
