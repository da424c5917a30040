"""GTSAM's Levenberg-Marquardt optimizer against vgraph's Python-driven one, on one graph.

GTSAM's optimizer hands each ``CustomFactor`` callback a copy of the whole ``Values`` (its
values have no Python object to lend), so a log's cost per linearisation grows with the log's
length; :func:`vgraph.graph.backends.levenberg_marquardt` calls ``graph.linearize(values)``
and ``graph.error(values)`` on Python's own values, which are lent without a copy. Both run the
same damping schedule and stopping rule here, on stage one's graph of a simulated log (first
pass, no attitude keys), and the script prints CPU seconds, linearisations and final costs.

A second table: one ``CustomFactor`` per key over 600 keys, beside 0 or 2,000 more keys that
only priors touch: the time of one ``graph.linearize`` against one Gauss-Newton iteration of
GTSAM's optimizer (which linearises once).

Usage::

    python benchmarks/bench_lm_driver.py [--scenario paper] [--noise 0.5] [--seed 1]
"""
import argparse
import sys
import time

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X, Y

import vgraph.graph.backends as backends
from vgraph.datasets.simulate import simulate_logs
from vgraph.flow import log_flows
from vgraph.graph import SmootherEstimator
from vgraph.graph.parameters import LM_COST_DECREASE_PER_DIM, LM_RELATIVE_ERROR_TOL
from vgraph.graph.prepare import prepare_log


def stage_one_graph(scenario, noise_px, seed):
    """(graph, initial values, params) of stage one's first pass on a simulated log."""
    _, (log,) = simulate_logs(scenario, (noise_px,), noise="uniform", seed=seed)
    est = SmootherEstimator()
    prepared = prepare_log(log_flows(log), log.camera, est.params)
    captured = {}
    real = backends.levenberg_marquardt

    def capture(graph, values, params, free_dims=None):
        if values.dim() > 1000 and not captured:
            captured["graph"] = (graph, gtsam.Values(values), params)
        return real(graph, values, params, free_dims)

    backends.levenberg_marquardt = capture
    try:
        est._rates(prepared, False, "rates")
    finally:
        backends.levenberg_marquardt = real
    return captured["graph"]


def gtsam_lm(graph, values, params):
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(int(params.max_iterations))
    lm.setRelativeErrorTol(LM_RELATIVE_ERROR_TOL)
    lm.setAbsoluteErrorTol(LM_COST_DECREASE_PER_DIM * float(values.dim()))
    opt = gtsam.LevenbergMarquardtOptimizer(graph, values, lm)
    return opt.optimize(), opt.iterations()


def copy_cost_rows():
    def err(this, values, H):
        x = values.atVector(this.keys()[0])
        if H is not None:
            H[0] = np.eye(3)
        return x - 1.0

    rows = []
    for extra in (0, 2000):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        for i in range(600):
            graph.add(gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(3, 1.0), [X(i)], err))
            values.insert(X(i), np.zeros(3))
        for i in range(extra):
            values.insert(Y(i), np.zeros(3))
            graph.add(gtsam.PriorFactorVector(Y(i), np.zeros(3),
                                              gtsam.noiseModel.Isotropic.Sigma(3, 1.0)))
        t0 = time.process_time()
        graph.linearize(values)
        t_lin = time.process_time() - t0
        gn = gtsam.GaussNewtonParams()
        gn.setMaxIterations(1)
        opt = gtsam.GaussNewtonOptimizer(graph, values, gn)
        t0 = time.process_time()
        opt.iterate()
        rows.append((extra, t_lin, time.process_time() - t0))
    return rows


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    graph, values, params = stage_one_graph(args.scenario, args.noise, args.seed)
    print(f"stage one, {args.scenario} {args.noise} px seed {args.seed}: {graph.size()} factors, "
          f"{values.dim()} dimensions, initial cost {graph.error(values):.1f}")
    t0 = time.process_time()
    ours = backends.levenberg_marquardt(graph, values, params)
    t_ours = time.process_time() - t0
    t0 = time.process_time()
    theirs, iterations = gtsam_lm(graph, values, params)
    t_theirs = time.process_time() - t0
    print(f"gtsam.LevenbergMarquardtOptimizer: {t_theirs:.1f} s CPU, {iterations} iterations, "
          f"cost {graph.error(theirs):.1f}")
    print(f"vgraph levenberg_marquardt:        {t_ours:.1f} s CPU, cost {graph.error(ours):.1f}"
          f"  (ratio {t_theirs / t_ours:.1f}x)")
    print("\nCustomFactor keys | other keys | graph.linearize s | one GN iteration s | ratio")
    for extra, t_lin, t_gn in copy_cost_rows():
        print(f"600 | {extra} | {t_lin:.3f} | {t_gn:.3f} | {t_gn / t_lin:.0f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
