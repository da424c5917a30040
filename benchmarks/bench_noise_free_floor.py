"""Where the noise-free rate floor comes from: the flow's differences, or the flight itself.

Two measurements on the simulated flight (noise-free unless ``--noise``):

1. **The truth's own floor.** The camera's attitude at the frames (``phi_rad``, ``theta_rad``,
   ``psi_rad`` of ``truth.csv``, the attitude the images are rendered from), differentiated
   with the 3-point and a 7-point central difference on SO(3)
   (``Log(R_{k-j}^T R_{k+j}) / (2 j dt)`` is odd in ``j dt``, so Richardson's weights apply),
   against the truth's body rates. What no estimator of the rates at a frame from the images
   can beat, by more than luck, with that stencil.
2. **The estimators** (per-frame J3 and the smoother) on flows of order 2 (3-point, the
   default) and 4 (5-point, :func:`vgraph.flow.flows_from_tracks` ``order=4``).

Prints RMS p, q, r deg/s (alpha, beta deg for the estimators) and, for the truth's floor, the
frames with the largest 7-point error.

Usage::

    python benchmarks/bench_noise_free_floor.py [--scenario paper] [--noise 0.0] [--seed 0]
        [--estimators frame,smoother]
"""
import argparse
import time

import gtsam
import numpy as np

from vgraph.datasets.simulate import simulate_logs
from vgraph.evaluate import evaluate
from vgraph.factors.frames import rotation_ned_from_body
from vgraph.flow import flows_from_tracks
from vgraph.pipeline import estimate_flows
from vgraph.results import estimates_to_columns


def attitude_rates(truth, half_widths):
    """Body rates from the truth attitude by symmetric differences on SO(3), rad/s.

    Parameters
    ----------
    truth : table
        ``t_s`` (uniform steps), ``phi_rad``, ``theta_rad``, ``psi_rad``.
    half_widths : sequence of int
        ``(1,)``: the 3-point difference; ``(1, 2, 3)``: the 7-point one (Richardson).

    Returns
    -------
    frames : array, shape (M,), int
    rates : array, shape (M, 3), body axes, rad/s
    """
    dt = float(np.median(np.diff(truth["t_s"])))
    R = [gtsam.Rot3(rotation_ned_from_body(*a))
         for a in zip(truth["phi_rad"], truth["theta_rad"], truth["psi_rad"])]
    m = max(half_widths)
    frames = np.arange(m, len(R) - m)
    # Richardson weights c_j with sum c_j j^(2i) = [i == 0] for i < len(half_widths)
    J = np.asarray(half_widths, dtype=float)
    c = np.linalg.solve(np.vander(J ** 2, increasing=True).T, np.eye(len(J))[0])
    rates = np.array([sum(cj * gtsam.Rot3.Logmap(R[k - j].between(R[k + j])) / (2 * j * dt)
                          for cj, j in zip(c, half_widths)) for k in frames])
    return frames, rates


def truth_floor(truth):
    true = np.column_stack([truth[f"{a}_rad_s"] for a in "pqr"])
    for name, widths in (("3-point", (1,)), ("7-point", (1, 2, 3))):
        frames, rates = attitude_rates(truth, widths)
        err = np.rad2deg(rates - true[frames])
        rms = np.sqrt(np.mean(err ** 2, axis=0))
        med = np.median(np.abs(err), axis=0)
        print(f"truth attitude, {name}: RMS p q r {rms[0]:.4f} {rms[1]:.4f} {rms[2]:.4f} deg/s;"
              f" median |error| {med[0]:.5f} {med[1]:.5f} {med[2]:.5f}")
    worst = np.argsort(-np.abs(err[:, 0]))[:10]
    print("  largest 7-point p errors (frame: deg/s): "
          + ", ".join(f"{frames[i]}: {abs(err[i, 0]):.3f}" for i in sorted(worst)))
    keep = np.ones(len(frames), bool)
    keep[worst] = False
    rms = np.sqrt(np.mean(err[keep] ** 2, axis=0))
    print(f"  without those 10 frames: RMS p q r {rms[0]:.4f} {rms[1]:.4f} {rms[2]:.4f} deg/s")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--noise", type=float, default=0.0, help="uniform pixel noise, px")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--estimators", default="frame,smoother",
                    help="modes of the J3 estimators, comma-separated")
    args = ap.parse_args(argv)
    _, (log,) = simulate_logs(args.scenario, (args.noise,), noise="uniform", seed=args.seed)
    print(f"{args.scenario}, {args.noise} px, seed {args.seed}: {len(log.truth['t_s'])} frames")
    truth_floor(log.truth)
    for mode in args.estimators.split(","):
        for order in (2, 4):
            flows = flows_from_tracks(log.tracks, log.camera, order=order)
            t0 = time.process_time()
            est = estimates_to_columns(estimate_flows(flows, log.camera, mode=mode))
            cpu = time.process_time() - t0
            ev = evaluate(est, log.truth)
            rms = [np.rad2deg(ev[q]["rms"]) for q in ("p", "q", "r", "alpha", "beta")]
            print(f"J3 {mode:9s} order {order}: RMS p q r {rms[0]:.4f} {rms[1]:.4f} "
                  f"{rms[2]:.4f} deg/s | alpha beta {rms[3]:.3f} {rms[4]:.3f} deg "
                  f"({ev['alpha']['n_used']} frames), {cpu:.1f} s CPU")


if __name__ == "__main__":
    main()
