"""What the chords' relative rotations add to stage one (attitude keys in the rate graph).

For each scenario, seed and estimator: the graph with ``chord_rotations`` off and on. Prints,
per run, the RMS errors (p, q, r deg/s; alpha, beta deg), RMS(error/sigma) and the share within
3 sigma of each quantity, the frames that report angles, and the CPU seconds.

Usage::

    python benchmarks/bench_attitude.py [--scenarios paper,cruise,low-slow] [--seeds 1,2,3]
        [--noise 0.5] [--estimators smoother] [--mounts]

``--mounts``: the synthetic logs of other cameras of ``bench_long_baseline.py --mounts``
instead of the scenarios. ``--pair-rotations LAGS`` (frames, e.g. ``3,8,15,45``): instead, how
well a pair's solve measures the rotation between frames that many apart, against the
integral of the flow-only stage one's rates (RMS error per camera axis, deg) and the mean and
median of its chi^2 / 3 with the pair's own covariance (before the reuse inflation).
"""
import argparse
import sys
import time

import gtsam
import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import QUANTITIES, evaluate
from vgraph.flow import log_flows
from vgraph.factors.frames import rotation_ned_from_body
from vgraph.graph import ESTIMATORS, SmootherEstimator
from vgraph.graph.chords import REUSE_INFLATION, attitude_chain
from vgraph.graph.prepare import prepare_log
from vgraph.results import estimates_to_columns


def run(estimator, rotations, flows, log):
    """(evaluate's result, CPU s) of one estimator on one log."""
    t0 = time.process_time()
    est = ESTIMATORS[estimator](chord_rotations=rotations).estimate(flows, log.camera)
    cpu = time.process_time() - t0
    return evaluate(estimates_to_columns(est), log.truth), cpu


def pair_rotations(log, lags):
    """Print the pair solve's rotation accuracy at each lag (frames) on one log."""
    est = SmootherEstimator()
    prepared = prepare_log(log_flows(log), log.camera, est.params)
    run, rates = est._rates(prepared, False, "rates")  # the flow-only first pass
    t = np.array([f.t_s for f in prepared.frames])
    truth = log.truth
    euler = np.column_stack([np.interp(t, truth["t_s"], truth[c])
                             for c in ("phi_rad", "theta_rad", "psi_rad")])
    R_true = np.array([rotation_ned_from_body(*e) for e in euler])
    Rb = prepared.R_body_paper
    omegas = np.array([r[0] for r in rates])
    print("lag frames | pairs | pair solve RMS deg (camera x y z) | rates' integral RMS deg | "
          "chi^2/3 mean, median")
    for lag in lags:
        solved, integrated, chi2 = [], [], []
        for j in range(lag, len(rates)):
            chord = run.chord_between(j - lag, j, omegas[j - lag:j + 1],
                                      rates[(2 * j - lag) // 2][1], prepared.sigma_flow)
            if chord is None:
                continue
            Q_true = Rb.T @ R_true[j - lag].T @ R_true[j] @ Rb
            e = gtsam.Rot3.Logmap(gtsam.Rot3(Q_true.T @ chord.Q))
            Q_rates = Rb.T @ attitude_chain(omegas[j - lag:j + 1], t[j - lag:j + 1])[-1] @ Rb
            solved.append(e)
            integrated.append(gtsam.Rot3.Logmap(gtsam.Rot3(Q_true.T @ Q_rates)))
            chi2.append(e @ np.linalg.solve(chord.cov_Q / REUSE_INFLATION, e) / 3.0)
        rms = lambda x: np.rad2deg(np.sqrt(np.mean(np.square(x), axis=0)))  # noqa: E731
        print(f"{lag} | {len(solved)} | " + " ".join(f"{x:.3f}" for x in rms(solved)) + " | "
              + " ".join(f"{x:.3f}" for x in rms(integrated))
              + f" | {np.mean(chi2):.2f}, {np.median(chi2):.2f}", flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="paper,cruise,low-slow")
    ap.add_argument("--seeds", type=number_list(int), default=[1, 2, 3])
    ap.add_argument("--noise", type=float, default=0.5, help="uniform half-width, px")
    ap.add_argument("--estimators", default="smoother")
    ap.add_argument("--mounts", action="store_true", help="synthetic logs of other cameras")
    ap.add_argument("--pair-rotations", type=number_list(int), default=None, metavar="LAGS",
                    help="the pair solve's rotation accuracy at these lags (frames) instead")
    args = ap.parse_args(argv)
    if args.pair_rotations:
        for scenario in args.scenarios.split(","):
            for seed in args.seeds:
                _, (log,) = simulate_logs(scenario, (args.noise,), noise="uniform", seed=seed)
                print(f"{scenario}, {args.noise} px, seed {seed}")
                pair_rotations(log, args.pair_rotations)
        return 0
    print("scenario seed estimator rotations | RMS p q r deg/s | alpha beta deg | "
          "z_rms p q r alpha beta | within 3 sigma % | angle frames | CPU s")
    if args.mounts:
        from bench_long_baseline import mount_logs  # the same logs as that benchmark's
        logs = mount_logs(args.seeds)
    else:
        logs = ((scenario, seed, simulate_logs(scenario, (args.noise,), noise="uniform",
                                               seed=seed)[1][0])
                for scenario in args.scenarios.split(",") for seed in args.seeds)
    for scenario, seed, log in logs:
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
