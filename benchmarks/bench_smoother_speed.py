"""The offline smoother's CPU time on the paper flight, stage by stage, with its accuracy.

Per seed: the default :class:`~vgraph.graph.SmootherEstimator` on the simulated paper flight
(uniform pixel noise), its CPU seconds (``time.process_time``, one core) in total and inside
each stage (the batch Levenberg-Marquardt solves, the frames' initial guesses, the chord
solves, the marginals, the track screening's test), the RMS error of p, q, r (deg/s) and
alpha, beta (deg), and the share of each within 3 sigma. The medians over the seeds close.

The stages are timed by wrapping the functions named in the table (a wrapped call's time
counts once, in its outermost stage); everything else (stage two's graph, the reports, the
screening's bookkeeping) is "other". The flows are computed before the clock starts (as
``vgraph estimate`` reads them), so the total is the smoother's alone.

Usage::

    python benchmarks/bench_smoother_speed.py [--seeds 1,2,3] [--noise 0.5]
        [--scenario paper]

Issue 8's target: the smoother on the 20 s paper flight in <= 10 s on one core.
"""
import argparse
import sys
import time
from contextlib import contextmanager

import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import QUANTITIES, evaluate
from vgraph.flow import log_flows
from vgraph.graph import SmootherEstimator
from vgraph.graph import backends, estimators, rates
from vgraph.results import estimates_to_columns

#: (stage, module, attribute) of each timed function.
STAGES = (("batch LM", backends.BatchBackend, "estimate"),
          ("marginals", backends.BatchBackend, "marginal"),
          ("initial guesses", rates, "initial_guess"),
          ("initial guesses", rates.RateStage, "search_valleys"),
          ("chords", estimators.TwoStageRun, "chord_between"),
          ("chords", estimators.TwoStageRun, "chords_between"),
          ("screening test", estimators, "inconsistent_tracks"))


@contextmanager
def stage_timer():
    """Wrap :data:`STAGES`' functions; yields ``{stage: CPU s}``, filled as they run."""
    spent = {name: 0.0 for name, _, _ in STAGES}
    active = []
    saved = []

    def wrap(name, fn):
        def timed(*args, **kwargs):
            if active:  # inside another timed stage: counted there
                return fn(*args, **kwargs)
            active.append(name)
            t0 = time.process_time()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[name] += time.process_time() - t0
                active.pop()
        return timed

    for name, owner, attr in STAGES:
        fn = getattr(owner, attr, None)
        if fn is None:  # an older version of the code (the "before" figures)
            continue
        saved.append((owner, attr, fn))
        setattr(owner, attr, wrap(name, fn))
    try:
        yield spent
    finally:
        for owner, attr, fn in saved:
            setattr(owner, attr, fn)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=number_list(int), default=[1, 2, 3])
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--scenario", default="paper")
    args = ap.parse_args(argv)
    names = list(dict.fromkeys(name for name, _, _ in STAGES))
    print("seed | CPU s total | " + " | ".join(names) + " | other | RMS p q r deg/s | "
          "alpha beta deg | within 3 sigma % p q r alpha beta")
    totals = []
    for seed in args.seeds:
        _, (log,) = simulate_logs(args.scenario, (args.noise,), noise="uniform", seed=seed)
        flows = log_flows(log)
        with stage_timer() as spent:
            t0 = time.process_time()
            est = SmootherEstimator().estimate(flows, log.camera)
            total = time.process_time() - t0
        ev = evaluate(estimates_to_columns(est), log.truth)
        rms = [np.rad2deg(ev[q]["rms"]) for q in QUANTITIES]
        w3 = [100 * ev[q]["within_3sigma"] for q in QUANTITIES]
        other = total - sum(spent.values())
        totals.append(total)
        print(f"{seed} | {total:.1f} | " + " | ".join(f"{spent[n]:.1f}" for n in names)
              + f" | {other:.1f} | {rms[0]:.3f} {rms[1]:.3f} {rms[2]:.3f} | "
              f"{rms[3]:.3f} {rms[4]:.3f} | " + " ".join(f"{x:.0f}" for x in w3), flush=True)
    print(f"median CPU s: {np.median(totals):.1f} (target <= 10 s on one core)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
