"""How close the estimators come to the Cramér-Rao bound: RMS, CRLB and efficiency.

For each log, the per-frame J3, the per-frame MLE (``--method mle``) and the default smoother:
per quantity the RMS error over the frames that give it, the bound's RMS sigma over the same
frames (the per-frame CRLB for J3 and the MLE, the graph's posterior bound for the smoother:
:mod:`vgraph.bounds`), the efficiency RMS / CRLB, RMS(error / sigma) and the frames; and the
estimator's CPU seconds (one process). Logs, built as the suite builds them
(:func:`vgraph.suite.logs.build_log`): the noisy paper flight (20 s, 0.5 px uniform, seed 1)
and the suite's far scene (``far-only``: points 1.5-6 km, 3 s, 0.5 px uniform); also
``near`` (:data:`NEAR`: a synthetic 3 s log, 150 points at 30-300 m, steady rates, 0.5 px
gaussian), where the per-frame bound can be reached.

Usage::

    python benchmarks/bench_bounds.py [--logs paper,far-only,near] [--seed 1]
        [--estimators j3,mle,smoother]
"""
import argparse
import time

import numpy as np

from vgraph.bounds import QUANTITIES
from vgraph.suite import load_suite
from vgraph.suite.entries import entry_from_dict
from vgraph.suite.logs import build_log, run_bounds
from vgraph.suite.runner import GRAPH_ESTIMATORS, _run_estimator

#: The noisy paper flight as a suite entry (the demo's Table 2 log).
PAPER = {"name": "paper", "duration_s": 20.0, "base": "paper", "noise": {"px": 0.5}}
#: A near synthetic scene with steady rates.
NEAR = {"name": "near", "duration_s": 3.0, "base": "synthetic",
        "synthetic": {"n_points": 150, "depth_range_m": [30.0, 300.0], "speed_m_s": 100.0,
                      "alpha_deg": 3.4, "beta_deg": 1.7, "rates_deg_s": [17.2, 5.7, -2.9]},
        "noise": {"px": 0.5, "kind": "gaussian"}}


def entries(names):
    """Suite entries by name: ``paper`` (:data:`PAPER`), ``near`` (:data:`NEAR`) or a shipped
    suite entry."""
    for name in names:
        if name in ("paper", "near"):
            yield entry_from_dict(PAPER if name == "paper" else NEAR, source="bench_bounds.py")
        else:
            yield load_suite([name])[0]


def run(entry, seed, estimators):
    """Rows (estimator, quantity, rms, crlb, z_rms, frames, cpu_s) on one log, SI units."""
    from vgraph.evaluate import associate
    from vgraph.bounds import bound_over_frames

    log = build_log(entry, seed, entry.duration_s)
    start = time.process_time()
    bound = run_bounds(entry, seed, entry.duration_s, log)
    bound_s = time.process_time() - start
    rows = []
    for name in estimators:
        est, errors, cpu = _run_estimator(log, name, time.process_time)
        pairs = associate(est, log.truth)
        kind = "graph" if name in GRAPH_ESTIMATORS else "frame"
        crlb = bound_over_frames(bound[kind], [pairs[q]["t_s"] for q in QUANTITIES])
        for q, c in zip(QUANTITIES, crlb):
            e = errors[q]
            rows.append((name, q, e["rms"] if e["present"] else np.nan, c,
                         e["z_rms"] if e["present"] else np.nan,
                         e["n"] if e["present"] else 0, cpu))
    return rows, bound_s, len(np.unique(log.tracks["frame"]))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--logs", default="paper,far-only,near")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--estimators", default="j3,mle,smoother")
    args = ap.parse_args(argv)
    estimators = args.estimators.split(",")
    for entry in entries(args.logs.split(",")):
        rows, bound_s, n_frames = run(entry, args.seed, estimators)
        print(f"\n{entry.name}, seed {args.seed}: {n_frames} frames; bounds {bound_s:.1f} s CPU")
        print(f"{'estimator':<10}{'quantity':<9}{'RMS':>9}{'CRLB':>9}{'RMS/CRLB':>10}"
              f"{'z_rms':>8}{'frames':>8}{'CPU s':>8}")
        last = None
        for name, q, rms, crlb, z, n, cpu in rows:
            f = np.rad2deg(1.0)
            eff = rms / crlb if np.isfinite(crlb) and crlb > 0 else np.nan
            print(f"{name if name != last else '':<10}{q:<9}{rms * f:>9.3f}{crlb * f:>9.3f}"
                  f"{eff:>10.2f}{z:>8.2f}{n:>8d}" + (f"{cpu:>8.1f}" if name != last else ""))
            last = name
    print("\nrates deg/s, angles deg; CRLB: per-frame bound (j3, mle), posterior bound of stage "
          "one's model (smoother: its alpha, beta without the chords)")


if __name__ == "__main__":
    main()
