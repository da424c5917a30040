"""How a chord's error follows the error of the rotation it is solved with.

For pairs of frames ``L`` apart on a simulated log, the chord of the flight path is solved from
the common tracks' rays (the Gauss-Newton of :func:`vgraph.graph.chords.pair_chord`, Huber per
track) with the relative rotation started at the truth's, perturbed by Gaussian noise of
``sigma`` deg per axis, and held near it by a prior of that sigma (``sigma`` 0: held at the
truth). Pairs with fewer than ``--city-tracks`` common tracks are the far-only scene
(``clutter``: on the paper flight, the background 5-12 km away). Prints the chord's RMS error,
deg, and the median of its Mahalanobis distance (``z``: about 1.18 if the covariance is honest)
per scene, for each baseline and rotation sigma.

In a far scene a rotation and a translation move the rays almost alike, so the chord needs
the rotation from elsewhere: the numbers say how well.

Usage::

    python benchmarks/bench_chord_rotation.py [--scenario paper] [--noise 0.5] [--seed 1]
        [--lags 45,90,150] [--sigmas 0,0.003,0.01,0.03]
"""
import argparse

import gtsam
import numpy as np

from vgraph.argtypes import number_list
from vgraph.datasets.simulate import simulate_logs
from vgraph.factors import track_factors as tf
from vgraph.factors.frames import rotation_ned_from_body
from vgraph.factors.gtsam_factors import robust_weights
from vgraph.flow import log_flows
from vgraph.graph.chords import _unit_rays, tangent_basis


def chord_with_rotation_prior(m_i, m_j, Q, c0, sigma_bearing, sigma_rot):
    """Chord (3,) and its 2x2 covariance, rad^2, with a prior of ``sigma_rot`` rad per axis on
    the rotation correction (``sigma_rot`` 0: the rotation held at ``Q``)."""
    I3, zero = np.eye(3), np.zeros(3)
    delta, c = np.zeros(3), c0 / np.linalg.norm(c0)
    held = sigma_rot <= 0.0   # the rotation is not a variable then
    P = np.zeros((3, 3)) if held else np.eye(3) / sigma_rot ** 2
    for it in range(8):
        Qd = Q @ gtsam.Rot3.Expmap(delta).matrix()
        if it < 2:
            sig = np.maximum(tf.coplanarity_sigma(I3, zero, Qd, c, m_i, m_j, sigma_bearing),
                             1e-3 * sigma_bearing)
        e, J = tf.coplanarity_residual(I3, zero, Qd, c, m_i, m_j, True)
        r = e / sig
        w = robust_weights(r, "huber", 1.345)
        B = tangent_basis(c)
        Jx = np.hstack([J[2], J[3] @ B]) / sig[:, None]
        Jw = Jx * w[:, None]
        H, g = Jw.T @ Jx, Jw.T @ r
        H[:3, :3] += P
        g[:3] += P @ delta
        if held:
            H[:3, :] = H[:, :3] = 0.0
            H[:3, :3] = np.eye(3)
            g[:3] = 0.0
        dx = -np.linalg.solve(H + 1e-12 * np.trace(H) * np.eye(5), g)
        delta = delta + dx[:3]
        c = c + B @ dx[3:]
        c /= np.linalg.norm(c)
    return c, np.linalg.inv(H)[3:, 3:]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--noise", type=float, default=0.5, help="uniform pixel noise, px")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lags", type=number_list(int), default=[45, 90, 150], help="frames")
    ap.add_argument("--sigmas", type=number_list(float), default=[0.0, 0.003, 0.01, 0.03],
                    help="rotation error and prior sigma, deg per axis")
    ap.add_argument("--city-tracks", type=int, default=120)
    ap.add_argument("--step", type=int, default=5, help="frames between pairs")
    args = ap.parse_args(argv)
    _, (log,) = simulate_logs(args.scenario, (args.noise,), noise="uniform", seed=args.seed)
    T, flows, Rbp = log.truth, log_flows(log), log.camera.R_body_paper
    sigma_bearing = max(args.noise, 0.01) / np.sqrt(3.0) / log.camera.fx
    R_nc = [rotation_ned_from_body(a, b, c) @ Rbp
            for a, b, c in zip(T["phi_rad"], T["theta_rad"], T["psi_rad"])]
    pos = np.column_stack([T["north_m"], T["east_m"], T["down_m"]])
    rng = np.random.default_rng(0)
    print(f"{args.scenario}, {args.noise} px, seed {args.seed}: chord error, deg RMS "
          "(median z) by scene")
    print(f"{'lag':>5s} {'rotation sigma deg':>19s} {'clutter':>18s} {'city':>18s}")
    for lag in args.lags:
        for s_deg in args.sigmas:
            out = {"clutter": ([], []), "city": ([], [])}
            for i in range(0, len(flows) - lag, args.step):
                a, b = flows[i], flows[i + lag]
                _, ia, ib = np.intersect1d(a.track_id, b.track_id, return_indices=True)
                if len(ia) < 8:
                    continue
                Q = R_nc[i].T @ R_nc[i + lag]
                s = np.deg2rad(s_deg)
                if s > 0:
                    Q = Q @ gtsam.Rot3.Expmap(rng.normal(0.0, s, 3)).matrix()
                truth = R_nc[i].T @ (pos[i + lag] - pos[i])
                truth /= np.linalg.norm(truth)
                c, cov = chord_with_rotation_prior(_unit_rays(a, ia), _unit_rays(b, ib), Q,
                                                   truth, sigma_bearing, s)
                d = tangent_basis(c).T @ (truth - c)
                err, z = out["clutter" if len(ia) < args.city_tracks else "city"]
                err.append(np.rad2deg(np.linalg.norm(d)))
                z.append(float(np.sqrt(d @ np.linalg.solve(cov, d))))
            cells = [f"{np.sqrt(np.mean(np.square(e))):8.3f} ({np.median(z):4.2f}) n{len(e):<3d}"
                     if e else f"{'-':>18s}" for e, z in out.values()]
            print(f"{lag:5d} {s_deg:19.3f} " + " ".join(cells))


if __name__ == "__main__":
    main()
