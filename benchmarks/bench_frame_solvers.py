"""Per-frame solve times of J1, J2, J3 (prints medians; no pass/fail).

Frames: 100 random features (60 x 47 deg field), depths 30-1500 m, random rates (0.3 rad/s per
axis), 150 m/s with random alpha, beta, nose camera, flow noise equivalent to 0.5 px at 30 fps.
BLAS is pinned to one thread so the figures are single-core.

    .venv/bin/python benchmarks/bench_frame_solvers.py [--frames 600] [--features 100]

``--breakdown`` also prints, for J3, the mean time per frame inside its main steps (each
function wrapped with ``time.perf_counter``; nested steps are included in their callers).

``--paper`` instead solves the simulated paper flight (noise-free and 0.5 px) at per-frame
feature budgets and prints, per method and budget, the median time per frame, the frames kept
(``ok``) and flagged ``no_parallax``, the RMS alpha/beta error of the kept frames and the RMS
rate error of every frame with rates:

    .venv/bin/python benchmarks/bench_frame_solvers.py --paper [--methods j1] \
        [--budgets 100,200,400,all]
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from vgraph.factors import frames  # noqa: E402
from vgraph import frame as fs  # noqa: E402
from vgraph.results import Status  # noqa: E402
from vgraph.synthetic_flow import random_frame  # noqa: E402

SPEED = 150.0


def make_frames(n_frames, n_features, seed=0, noise=0.5 / 554.0 * 30.0):
    """Random frames with flow noise, nose camera; returns (flows, R_body_paper)."""
    rng = np.random.default_rng(seed)
    R = frames.body_from_paper(frames.R_BODY_CAMERA_NOSE)
    out = []
    for k in range(n_frames):
        omega = rng.normal(scale=0.3, size=3)
        V = SPEED * frames.velocity_direction_from_wind_angles(rng.uniform(-0.2, 0.3),
                                                               rng.uniform(-0.2, 0.2))
        out.append(random_frame(rng, R, omega, V, n_features, flow_noise=noise, frame=k,
                                t_s=k / 30.0)[0])
    return out, R


def time_method(flows, R, method):
    times = np.empty(len(flows))
    statuses = {}
    for i, f in enumerate(flows):
        t0 = time.perf_counter()
        est = fs.solve_frame(f, R, method, trim_speed_m_s=SPEED)
        times[i] = time.perf_counter() - t0
        statuses[est.status] = statuses.get(est.status, 0) + 1
    return times, statuses


#: J3's steps timed by ``--breakdown``: (the module that calls it, function name).
_J3_STEPS = (("vgraph.frame.j3", "solve_j3_step1"),
             ("vgraph.frame.j3", "levenberg_marquardt_normal"),
             ("vgraph.frame.j3", "levenberg_marquardt"), ("vgraph.frame.j3", "linear_response"),
             ("vgraph.frame.solve", "fit_foe"), ("vgraph.frame.solve", "add_uncertainty"),
             ("vgraph.frame.uncertainty", "foe_sensitivity"),
             ("vgraph.frame.uncertainty", "wind_sigma_bound"))


def breakdown(flows, R):
    """Mean time per frame inside each of J3's steps, ms (wrapped with perf_counter)."""
    spent = {}
    originals = {}

    def timed(name, func):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return func(*args, **kwargs)
            finally:
                spent[name] = spent.get(name, 0.0) + time.perf_counter() - t0
        return wrapper

    for module, name in _J3_STEPS:
        mod = importlib.import_module(module)
        originals[module, name] = getattr(mod, name)
        setattr(mod, name, timed(name, originals[module, name]))
    try:
        t0 = time.perf_counter()
        for f in flows:
            fs.solve_frame(f, R, "j3")
        total = time.perf_counter() - t0
    finally:
        for (module, name), func in originals.items():
            setattr(importlib.import_module(module), name, func)
    print(f"J3 breakdown (mean per frame, wrapped): all {1e3 * total / len(flows):.3f} ms")
    for _, name in _J3_STEPS:
        print(f"  {name:28s} {1e3 * spent.get(name, 0.0) / len(flows):.3f} ms")


def paper_log(methods, budgets):
    """Accuracy and time of the per-frame methods on the simulated paper flight per budget."""
    from vgraph.datasets.scenario import load_scenario
    from vgraph.datasets.simulate import log_from_scene, simulate_scene
    from vgraph.flow import log_flows

    sc = load_scenario("paper")
    truth, _, obs = simulate_scene(sc)
    for noise in (0.0, 0.5):
        log = log_from_scene(sc, truth, obs, noise_px=noise, seed=0)
        flows, tr = log_flows(log), log.truth
        R, trim = log.camera.R_body_paper, log.camera.trim_speed_m_s
        for method in methods:
            for budget in budgets:
                times, est = [], []
                for f in flows:
                    t0 = time.perf_counter()
                    est.append(fs.solve_frame(f, R, method, trim, max_features=budget))
                    times.append(time.perf_counter() - t0)
                t = np.array([e.t_s for e in est])
                ok = np.array([e.status == Status.OK for e in est])
                flagged = sum(e.status == Status.NO_PARALLAX for e in est)

                def rms(x, col, use):
                    err = np.array(x)[use] - np.interp(t[use], tr["t_s"], tr[col])
                    return np.rad2deg(np.sqrt(np.mean(err ** 2)))

                om = np.array([e.omega for e in est])
                has = np.all(np.isfinite(om), axis=1)
                rates = [rms(om[:, i], c, has) for i, c in enumerate(("p_rad_s", "q_rad_s",
                                                                      "r_rad_s"))]
                print(f"{noise:.1f} px {method} budget {budget or 'all'}: median "
                      f"{1e3 * np.median(times):.1f} ms/frame, total {sum(times):.1f} s; ok "
                      f"{ok.sum()}, no_parallax {flagged}; ok-frame RMS alpha "
                      f"{rms([e.alpha for e in est], 'alpha_rad', ok):.3f} deg, beta "
                      f"{rms([e.beta for e in est], 'beta_rad', ok):.3f} deg; rates (all "
                      f"frames) p q r {rates[0]:.3f} {rates[1]:.3f} {rates[2]:.3f} deg/s",
                      flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--features", type=int, default=100)
    ap.add_argument("--methods", default="j3,j2,j1")
    ap.add_argument("--paper", action="store_true", help="the simulated paper flight instead")
    ap.add_argument("--budgets", default="100,200,400,all")
    ap.add_argument("--breakdown", action="store_true", help="J3's time per step as well")
    args = ap.parse_args()
    if args.paper:
        budgets = [None if b == "all" else int(b) for b in args.budgets.split(",")]
        paper_log(args.methods.split(","), budgets)
        return
    flows, R = make_frames(args.frames, args.features)
    fs.solve_frame(flows[0], R, "j3")  # warm-up
    print(f"{args.frames} frames x {args.features} features, one thread")
    for method in args.methods.split(","):
        times, statuses = time_method(flows, R, method)
        ms = 1e3 * times
        print(f"{method}: median {np.median(ms):.3f} ms, p90 {np.percentile(ms, 90):.3f} ms, "
              f"max {ms.max():.2f} ms, total {times.sum():.2f} s; statuses {statuses}")
    t = []
    for f in flows:
        t0 = time.perf_counter()
        fs.solve_j3_rates(f)
        t.append(time.perf_counter() - t0)
    print(f"solve_j3_rates alone: median {1e3 * np.median(t):.3f} ms")
    if args.breakdown:
        breakdown(flows, R)


if __name__ == "__main__":
    main()
