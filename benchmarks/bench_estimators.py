"""Speed (and, with ``--study``, accuracy) of the factor-graph estimators on synthetic flow.

Prints medians from one run:

* the Python cost of one ``CustomFactor`` callback (per-feature factor, linearisation);
* the whole per-frame J3 solve (``vgraph.frame.solve_frame``);
* ``smoother`` total over ``--frames`` frames with ``--features`` features each (one factor per
  frame, the default; one per feature over ``--feature-layout-frames`` frames);
* ``isam2`` total over the same log;
* ``fixed-lag`` time per frame, and its medians over frames 0-600 vs the last 600 of a
  ``--long-frames`` log (ratio);
* the default ``smoother`` over ``--large-frames`` frames with ``--large-features`` features each.

``--study`` adds the accuracy figures behind :class:`vgraph.graph.GraphParameters`'s
defaults (whitened vs raw residual, robust kernel on clean and outlier data, rate and wind-angle
spectral densities, ``max_features``), on an F-16-like manoeuvre: rates up to 1.5 rad/s that
change within 0.5 s, uniform +-0.5 px pixel noise as in the paper.

``--flights`` prints the same figures on the simulated flights (``vgraph.datasets.scenario``:
``paper``, ``cruise``, ``low-slow``; noise-free and uniform +-0.5 px, seed 0): per-frame J3
(``vgraph.frame.solve_log``), the default smoother and the fixed-lag smoother, RMS of
p, q, r (deg/s, every frame) and alpha, beta (deg, frames with a finite estimate; ``@J3`` on the
frames where J3 reports them), RMS of error / sigma, and CPU seconds. ``--flight-sweep`` adds the
paper flight's sweeps behind the defaults (docs/tuning.md#factor-graph).

Synthetic flows are made directly from the flow model (Eqs. 15a-15b) at random image points and
depths, with the pixel noise carried through central differences, so logs of any size build
quickly.

Usage: ``python benchmarks/bench_estimators.py [--frames 600 --features 100 --long-frames 6000
--large-frames 300 --large-features 2000 --lag 1.0] [--study] [--flights] [--flight-sweep]
[--skip-speed]``
"""
import argparse
import sys
import time

import gtsam
import numpy as np
from gtsam.symbol_shorthand import T, W

from vgraph.datasets.camera import CameraModel
from vgraph.factors import frames
from vgraph.factors import gtsam_factors as gf
from vgraph.graph import FixedLagEstimator, IncrementalEstimator, SmootherEstimator
from vgraph.results import Status
from vgraph.synthetic_flow import manoeuvre_flows

FPS = 30.0
SPEED_M_S = 150.0


# --------------------------------------------------------------------------- synthetic manoeuvre

def _ramp(x):
    """0 before 0, 1 after 1, raised cosine between."""
    x = np.clip(x, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * x)


def _pulse(t, t0, t1, rise=0.5):
    return _ramp((t - t0) / rise) - _ramp((t - t1) / rise)


def manoeuvre(t):
    """F-16-like 20 s manoeuvre, repeated: (omega_body (3,), alpha, beta), rad/s and rad.

    Level, a pull-up (q 0.5 rad/s), a roll to inverted (p -1.5 rad/s), inverted with pitch rate,
    a roll back (p +1.5 rad/s), nose-high recovery; each change takes 0.5 s.
    """
    t = np.mod(t, 20.0)
    p = -1.5 * _pulse(t, 5.0, 6.6) + 1.5 * _pulse(t, 10.0, 11.6) + 0.05 * np.sin(3.0 * t)
    q = 0.5 * _pulse(t, 2.0, 4.5) + 0.3 * _pulse(t, 7.0, 9.5) + 0.15 * _pulse(t, 12.5, 16.0)
    r = 0.1 * _pulse(t, 5.0, 6.6) - 0.1 * _pulse(t, 10.0, 11.6) + 0.03 * np.sin(1.1 * t)
    alpha = 0.05 + 0.12 * _pulse(t, 2.0, 4.5) + 0.06 * _pulse(t, 7.0, 9.5)
    beta = 0.03 * _pulse(t, 5.0, 6.6) - 0.03 * _pulse(t, 10.0, 11.6)
    return np.array([p, q, r]), float(alpha), float(beta)


def make_flows(n_frames, n_features, camera, noise_px=0.5, outlier_fraction=0.0,
               outlier_px=20.0, seed=0, far_fraction=0.05):
    """Flows of :func:`manoeuvre` at 150 m/s with uniform pixel noise of half-width
    ``noise_px`` and a share ``far_fraction`` of features at 2-5 km
    (:func:`vgraph.synthetic_flow.manoeuvre_flows`). Returns (flows, truth: ``omega`` (F, 3)
    body rad/s, ``alpha``, ``beta`` (F,) rad)."""
    return manoeuvre_flows(camera, manoeuvre, n_frames, n_features, speed_m_s=SPEED_M_S, fps=FPS,
                           noise_px=noise_px, noise="uniform", far_fraction=far_fraction,
                           outlier_fraction=outlier_fraction, outlier_px=outlier_px, seed=seed)


def errors(estimates, truth, skip=5):
    """RMS errors (p, q, r in rad/s; alpha, beta in deg), skipping the first ``skip`` frames."""
    w = np.array([e.omega for e in estimates])[skip:]
    a = np.array([e.alpha for e in estimates])[skip:]
    b = np.array([e.beta for e in estimates])[skip:]
    rms = lambda x: float(np.sqrt(np.mean(np.square(x))))  # noqa: E731
    dw = w - truth["omega"][skip:]
    return (rms(dw[:, 0]), rms(dw[:, 1]), rms(dw[:, 2]),
            np.rad2deg(rms(a - truth["alpha"][skip:])), np.rad2deg(rms(b - truth["beta"][skip:])))


def _fmt(errs):
    return ("p {:.4f} q {:.4f} r {:.4f} rad/s  alpha {:.3f} beta {:.3f} deg".format(*errs))


def _camera(pitch_down_deg=0.0):
    a = np.deg2rad(pitch_down_deg)
    Ry = np.array([[np.cos(a), 0, -np.sin(a)], [0, 1, 0], [np.sin(a), 0, np.cos(a)]])
    return CameraModel.from_fov(640, 480, np.deg2rad(60.0),
                                R_body_camera=Ry @ frames.R_BODY_CAMERA_NOSE)


# --------------------------------------------------------------------------- speed

def callback_cost(camera, n=200, repeats=20):
    """Median microseconds: per-feature CustomFactor linearisation and error evaluation, one
    per-frame factor of ``n`` features, and a do-nothing CustomFactor's linearisation."""
    flows, truth = make_flows(1, n, camera)
    f, R = flows[0], camera.R_body_paper
    v = gtsam.Values()
    v.insert(W(0), truth["omega"][0])
    v.insert(T(0), gtsam.Unit3(R.T @ np.array([1.0, 0.0, 0.05])))
    graph = gtsam.NonlinearFactorGraph()
    noise = gf.noise_model(0.01, "huber")
    for i in range(n):
        graph.add(gf.rates_foe_factor(W(0), T(0), f.mu[i], f.nu[i], f.mu_dot[i], f.nu_dot[i], R,
                                      noise))
    lin, err = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        graph.linearize(v)
        lin.append((time.perf_counter() - t0) / n * 1e6)
        t0 = time.perf_counter()
        graph.error(v)
        err.append((time.perf_counter() - t0) / n * 1e6)
    # the floor: a CustomFactor whose callback does nothing but return constants
    e0, H0, H1 = np.zeros(1), np.zeros((1, 3), order="F"), np.zeros((1, 2), order="F")

    def trivial(this, values, H):
        if H is not None:
            H[0], H[1] = H0, H1
        return e0

    floor = gtsam.NonlinearFactorGraph()
    for i in range(n):
        floor.add(gtsam.CustomFactor(noise, [W(0), T(0)], trivial))
    fl = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        floor.linearize(v)
        fl.append((time.perf_counter() - t0) / n * 1e6)
    frame = gtsam.NonlinearFactorGraph()
    frame.add(gf.rates_foe_frame_factor(W(0), T(0), f.mu, f.nu, f.mu_dot, f.nu_dot, R, 0.01,
                                        "huber"))
    fr = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        frame.linearize(v)
        fr.append((time.perf_counter() - t0) * 1e6)
    return (float(np.median(lin)), float(np.median(err)), float(np.median(fr)),
            float(np.median(fl)))


def j3_time(flows, camera):
    """Median seconds of the whole per-frame J3 solve (rates, FOE, parallax step, sigmas)."""
    from vgraph.frame import solve_frame
    times = []
    for flow in flows:
        t0 = time.perf_counter()
        solve_frame(flow, camera.R_body_paper, "j3")
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def timed_frames(estimator, flows, camera):
    """(estimates, wall seconds of each frame) of ``estimator``, timed by its progress callback
    (the fixed-lag smoother reports once per frame)."""
    times, last = [], [0.0]

    def tick(stage, done, total):
        now = time.perf_counter()
        if done:
            times.append(now - last[0])
        last[0] = now

    return estimator.estimate(flows, camera, progress=tick), times


def speed(args):
    cam = _camera()
    lin, err, frame_us, floor = callback_cost(cam)
    print(f"CustomFactor callback, per feature: linearise {lin:.1f} us, error {err:.1f} us "
          f"(do-nothing callback: {floor:.1f} us); one per-frame factor of 200 features: "
          f"linearise {frame_us:.0f} us")
    flows, truth = make_flows(args.frames, args.features, cam, seed=1)
    t = j3_time(flows[:min(len(flows), 100)], cam)
    print(f"per-frame J3 solve (with sigmas): {t * 1e3:.2f} ms median ({args.features} features)")
    for layout, n in (("frame", args.frames), ("feature", min(args.frames,
                                                              args.feature_layout_frames))):
        t0 = time.perf_counter()
        est = SmootherEstimator(layout=layout).estimate(flows[:n], cam)
        el = time.perf_counter() - t0
        print(f"smoother, layout {layout}: {n} frames x {args.features} features: "
              f"{el:.2f} s total; {_fmt(errors(est, {k: v[:n] for k, v in truth.items()}))}")
    t0 = time.perf_counter()
    est = IncrementalEstimator().estimate(flows, cam)
    print(f"isam2: {args.frames} frames x {args.features} features: "
          f"{time.perf_counter() - t0:.2f} s total; {_fmt(errors(est, truth))}")
    fl = FixedLagEstimator(lag_s=args.lag)
    est, times = timed_frames(fl, flows, cam)
    print(f"fixed-lag ({args.lag} s), {args.frames} frames x {args.features} features: "
          f"{np.median(times) * 1e3:.2f} ms/frame median; {_fmt(errors(est, truth))}")
    long_flows, _ = make_flows(args.long_frames, args.features, cam, seed=2)
    ft = np.array(timed_frames(fl, long_flows, cam)[1])
    n = min(600, len(ft) // 2)
    early, late = np.median(ft[:n]) * 1e3, np.median(ft[-n:]) * 1e3
    print(f"fixed-lag, {args.long_frames}-frame log: frames 0-{n} {early:.2f} ms/frame, frames "
          f"{len(ft) - n}-{len(ft)} {late:.2f} ms/frame median (ratio late/early "
          f"{late / early:.2f}); slowest frame {ft.max() * 1e3:.1f} ms")
    big, truth_big = make_flows(args.large_frames, args.large_features, cam, seed=3)
    t0 = time.perf_counter()
    est = SmootherEstimator().estimate(big, cam)
    print(f"default smoother, {args.large_frames} frames x {args.large_features} features: "
          f"{time.perf_counter() - t0:.2f} s total; {_fmt(errors(est, truth_big))}")


# --------------------------------------------------------------------------- accuracy study

def _run(estimator, flows, cam, truth):
    t0 = time.perf_counter()
    est = estimator.estimate(flows, cam)
    return errors(est, truth), time.perf_counter() - t0


def study(args):
    n = args.study_frames
    for tilt in (0.0, 25.0):
        cam = _camera(tilt)
        clean, truth = make_flows(n, args.features, cam, seed=10)
        dirty, truth_d = make_flows(n, args.features, cam, seed=10, outlier_fraction=0.05)
        print(f"--- camera pitched down {tilt:.0f} deg, {n} frames x {args.features} features, "
              f"+-0.5 px")
        for whitened in (True, False):
            for kernel in ("huber", "cauchy", None):
                e, el = _run(SmootherEstimator(whitened=whitened, robust_kernel=kernel), clean,
                             cam, truth)
                e2, _ = _run(SmootherEstimator(whitened=whitened, robust_kernel=kernel), dirty,
                             cam, truth_d)
                print(f"whitened={whitened!s:5} kernel={kernel!s:6} clean: {_fmt(e)} | 5% "
                      f"outliers 20 px: {_fmt(e2)}  ({el:.1f} s)")
    cam = _camera()
    clean, truth = make_flows(n, args.features, cam, seed=11)
    print("--- rate spectral density q (rad^2/s^3), nose camera, clean +-0.5 px")
    for q in (1e-4, 1e-3, 3e-3, 1e-2, 1e-1, 1e8):
        e, _ = _run(SmootherEstimator(rate_psd=q), clean, cam, truth)
        print(f"rate_psd {q:8g}: {_fmt(e)}")
    print("--- wind-angle spectral density (rad^2/s)")
    for qa in (1e-6, 1e-5, 1e-4, 1e-3, 1e8):
        e, _ = _run(SmootherEstimator(wind_angle_psd=qa), clean, cam, truth)
        print(f"wind_angle_psd {qa:8g}: {_fmt(e)}")
    print("--- direction spectral density (rad^2/s)")
    for qd in (1e-4, 1e-3, 3e-3, 1e-2, 1e8):
        e, _ = _run(SmootherEstimator(direction_psd=qd), clean, cam, truth)
        print(f"direction_psd {qd:8g}: {_fmt(e)}")
    print("--- fixed-lag and isam2 vs smoother (defaults)")
    for name, est in (("smoother", SmootherEstimator()), ("isam2", IncrementalEstimator()),
                      ("fixed-lag 1 s", FixedLagEstimator(lag_s=1.0))):
        e, el = _run(est, clean, cam, truth)
        print(f"{name:14}: {_fmt(e)}  ({el:.1f} s)")
    print(f"--- max_features, {args.study_frames} frames x 2000 features")
    big, truth_b = make_flows(n, 2000, cam, seed=12)
    for m in (25, 50, 100, 200, 400):
        e, el = _run(SmootherEstimator(max_features=m, max_wind_features=max(25, m // 2)), big,
                     cam, truth_b)
        print(f"max_features {m:4d}: {_fmt(e)}  ({el:.2f} s)")


_FLIGHT_COLUMNS = ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad")


def flight_logs(name):
    """{noise_px: (flows, camera, truth)} of scenario ``name``, noise-free and +-0.5 px."""
    from vgraph.datasets.simulate import simulate_logs
    from vgraph.flow import log_flows

    _, logs = simulate_logs(name, (0.0, 0.5), seed=0)
    return {noise: (log_flows(log), log.camera, log.truth)
            for noise, log in zip((0.0, 0.5), logs)}


def flight_scores(columns, truth, mask=None):
    """(RMS per column in deg/s or deg, RMS of error / sigma per column) over finite frames."""
    rms, nerr = [], []
    for name in _FLIGHT_COLUMNS:
        e = columns[name] - np.interp(columns["t_s"], truth["t_s"], truth[name])
        use = np.isfinite(e) if mask is None else np.isfinite(e) & mask
        rms.append(np.rad2deg(np.sqrt(np.mean(e[use] ** 2))) if use.any() else np.nan)
        z = e[use] / columns["sigma_" + name][use]
        nerr.append(np.sqrt(np.mean(z ** 2)) if np.isfinite(z).any() else np.nan)
    return rms, nerr


def _flight_line(tag, columns, truth, cpu, j3_ok=None):
    rms, nerr = flight_scores(columns, truth)
    line = f"{tag:34s} {rms[0]:6.3f} {rms[1]:6.3f} {rms[2]:6.3f} | {rms[3]:6.2f} {rms[4]:6.2f}"
    if j3_ok is not None:
        at = flight_scores(columns, truth, j3_ok)[0]
        line += f" (@J3 {at[3]:5.2f} {at[4]:5.2f})"
    flagged = int(np.sum(np.asarray(columns["status"]) == Status.NO_PARALLAX))
    return (line + f"  err/sigma {' '.join(f'{x:5.2f}' for x in nerr)}  no_parallax {flagged:3d}"
            f"  {cpu:5.1f} s")


def flights(args):
    from vgraph.frame import solve_log
    from vgraph.results import estimates_to_columns

    print("--- simulated flights: RMS p q r deg/s | alpha beta deg (finite frames); err/sigma "
          "p q r alpha beta; frames flagged no_parallax; CPU")
    for name in ("paper", "cruise", "low-slow"):
        for noise, (flows, cam, truth) in flight_logs(name).items():
            t0 = time.perf_counter()
            j3 = estimates_to_columns(solve_log(flows, cam, "j3"))
            cpu = time.perf_counter() - t0
            ok = j3["status"] == Status.OK
            print(_flight_line(f"{name} {noise} px  per-frame J3", j3, truth, cpu, ok))
            runs = [("smoother", SmootherEstimator()),
                    (f"fixed-lag {args.lag:g} s", FixedLagEstimator(lag_s=args.lag))]
            if args.flight_sweep and name == "paper":
                for key, values in (("rate_psd", (3e-4, 3e-3, 3e-2, 3e-1)),
                                    ("wind_angle_psd", (1e-4, 1e-3, 1e-2, 1e-1)),
                                    ("direction_psd", (1e-4, 1e-3, 3e-3, 1e-2, 1e-1, 1.0)),
                                    ("robust_threshold", (1.345, 3.0)),
                                    ("max_features", (100, 2000)),
                                    ("valley_search_deg", (0.0, 15.0, 20.0, 25.0, 30.0)),
                                    ("pixel_noise_px", (0.3,))):
                    runs += [(f"smoother {key}={v:g}", SmootherEstimator(**{key: v}))
                             for v in values]
                # the parallax gate without the valley search; the valley search causally
                runs += [(f"smoother min_parallax_snr={v:g} no valley search",
                          SmootherEstimator(min_parallax_snr=v, valley_search_deg=0.0))
                         for v in (0.0, 2.0, 3.0, 4.0)]
                runs.append((f"fixed-lag {args.lag:g} s valley_search_deg=20",
                             FixedLagEstimator(lag_s=args.lag, valley_search_deg=20.0)))
            for tag, est in runs:
                t0 = time.perf_counter()
                cols = estimates_to_columns(est.estimate(flows, cam))
                cpu = time.perf_counter() - t0
                print(_flight_line(f"{name} {noise} px  {tag}", cols, truth, cpu, ok), flush=True)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--features", type=int, default=100)
    ap.add_argument("--feature-layout-frames", type=int, default=100,
                    help="frames of the (slow) one-factor-per-feature smoother run")
    ap.add_argument("--long-frames", type=int, default=6000)
    ap.add_argument("--large-frames", type=int, default=300)
    ap.add_argument("--large-features", type=int, default=2000)
    ap.add_argument("--lag", type=float, default=1.0)
    ap.add_argument("--study", action="store_true", help="accuracy figures behind the defaults")
    ap.add_argument("--study-frames", type=int, default=300)
    ap.add_argument("--flights", action="store_true",
                    help="accuracy and CPU on the simulated paper, cruise and low-slow flights")
    ap.add_argument("--flight-sweep", action="store_true",
                    help="with --flights: sweep the defaults on the paper flight")
    ap.add_argument("--skip-speed", action="store_true")
    args = ap.parse_args(argv)
    if not args.skip_speed:
        speed(args)
    if args.study:
        study(args)
    if args.flights:
        flights(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
