"""The rates' slope prior (``GraphParameters.rate_acceleration_psd``) on the 20 s flights.

Prints, per flight and seed (uniform pixel noise), the RMS of p, q, r (deg/s) and alpha, beta
(deg) and their RMS(error / sigma), for the walk alone (the default) and each setting given,
then the means over the seeds; with ``auto`` also the densities it chose per axis. One run:
the figures of docs/tuning.md#the-rates-slope-prior-session-11.

Usage: ``python benchmarks/bench_slope_prior.py [--flights paper cruise low-slow] [--seeds
1,2,3] [--noise-px 0.5] [--mode smoother] [--settings off 0.045 auto]``
"""
import argparse
import time

import numpy as np

from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import evaluate
from vgraph.flow import log_flows
from vgraph.graph.chunked import smooth
from vgraph.graph.prepare import prepare_log
from vgraph.pipeline import make_estimator
from vgraph.results import estimates_to_columns

QUANTITIES = ("p", "q", "r", "alpha", "beta")


def setting(text):
    """``off``, ``auto`` or a density (rad^2/s^5)."""
    if text in ("off", "auto"):
        return text
    value = float(text)
    if not value > 0:
        raise argparse.ArgumentTypeError(f"a setting is off, auto or a positive density, "
                                         f"got {text!r}")
    return value


def run(log, flows, mode, psd):
    """(RMS (5,) in deg/s and deg, z_rms (5,), CPU s, the densities used or None)."""
    estimator = make_estimator(mode, rate_acceleration_psd=None if psd == "off" else psd)
    used = None      # what auto chose: the log prepared once more (its J3 solves again)
    if psd == "auto":
        used = prepare_log(flows, log.camera, estimator.params,
                           causal=estimator.causal).acceleration_psd
    t0 = time.process_time()
    est = (smooth(estimator, flows, log.camera) if mode == "smoother"
           else estimator.estimate(flows, log.camera))
    cpu = time.process_time() - t0
    ev = evaluate(estimates_to_columns(est), log.truth)
    rms = np.rad2deg([ev[q]["rms"] for q in QUANTITIES])
    z = np.array([ev[q]["z_rms"] for q in QUANTITIES])
    return rms, z, cpu, used


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--flights", nargs="+", default=["paper", "cruise", "low-slow"])
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--noise-px", type=float, default=0.5)
    ap.add_argument("--mode", default="smoother", choices=("smoother", "isam2", "fixed-lag"))
    ap.add_argument("--settings", nargs="+", type=setting, default=["off", 0.045, "auto"])
    args = ap.parse_args()
    seeds = [int(s) for s in args.seeds.split(",")]
    print(f"{args.mode}, {args.noise_px} px uniform; RMS p q r deg/s | alpha beta deg; "
          f"z = RMS(error / sigma)")
    for flight in args.flights:
        rows = {s: [] for s in args.settings}
        for seed in seeds:
            _, (log,) = simulate_logs(flight, (args.noise_px,), noise="uniform", seed=seed)
            flows = log_flows(log)
            for s in args.settings:
                rms, z, cpu, used = run(log, flows, args.mode, s)
                rows[s].append(rms)
                psd = "" if used is None else " psd " + " ".join(f"{x:.1e}" for x in used)
                print(f"{flight:9s} seed {seed} {str(s):6s} "
                      + " ".join(f"{x:.3f}" for x in rms[:3]) + " | "
                      + " ".join(f"{x:.3f}" for x in rms[3:]) + "  z "
                      + " ".join(f"{x:.2f}" for x in z) + f"  {cpu:.1f} s CPU{psd}", flush=True)
        for s in args.settings:
            mean = np.mean(rows[s], axis=0)
            print(f"{flight:9s} mean   {str(s):6s} " + " ".join(f"{x:.3f}" for x in mean[:3])
                  + " | " + " ".join(f"{x:.3f}" for x in mean[3:]))


if __name__ == "__main__":
    main()
