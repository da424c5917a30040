"""Every estimator's estimates on the demo's two logs, for checking that a change keeps them.

Simulates the demo's ``paper`` flight noise-free and with 0.5 px uniform noise (seed 0), runs
per-frame J1, J2, J3 and the smoother, iSAM2 and fixed-lag graphs on both, and writes one
``<case>_<method>_<mode>.csv`` per run into DIR (floats by repr, so equal files mean
bit-identical estimates). Compare two trees with ``diff -r``::

    python benchmarks/write_demo_estimates.py before/   # on the old commit
    python benchmarks/write_demo_estimates.py after/    # on the new one
    diff -r before after && echo bit-identical

Takes about two minutes.
"""
import argparse
import sys
import time
from pathlib import Path

from vgraph.datasets.flightlog import write_estimates
from vgraph.datasets.simulate import simulate_logs
from vgraph.flow import log_flows
from vgraph.pipeline import estimate_flows
from vgraph.results import estimates_to_columns

RUNS = (("j1", "frame"), ("j2", "frame"), ("j3", "frame"),
        ("j3", "smoother"), ("j3", "isam2"), ("j3", "fixed-lag"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("out", metavar="DIR", help="directory to write the estimates into")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    _, logs = simulate_logs("paper", (0.0, 0.5), noise="uniform", seed=0)
    for case, log in zip(("noise-free", "noisy"), logs):
        flows = log_flows(log)
        for method, mode in RUNS:
            start = time.process_time()
            est = estimate_flows(flows, log.camera, method=method, mode=mode)
            write_estimates(out / f"{case}_{method}_{mode}.csv", estimates_to_columns(est))
            print(f"{case:10s} {method} {mode:9s} {time.process_time() - start:6.1f} s CPU",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
