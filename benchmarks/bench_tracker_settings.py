"""Tracker settings across rendered flights: estimator errors against the truth, and speed.

For each scenario (and city seed), the flight is simulated and rendered once into ``DIR``
(``vgraph simulate --render``, kept for later runs), then tracked with each setting
(:func:`vgraph.tracker.track_log`) and estimated by per-frame J3 and the J3 smoother with their
defaults. Per scenario x setting it prints the RMS errors (p, q, r deg/s | alpha, beta deg), the
frames giving alpha and beta, and the tracking CPU time; then each setting's tracking speed on
the first flight, the settings timed in turn for ``--rounds`` rounds in this one process (CPU
medians, frames/s and the ratio to the first setting). This is how the tracker's defaults were
chosen (docs/tuning.md, "Tracker defaults").

Usage: ``python benchmarks/bench_tracker_settings.py --dir DIR [--scenarios paper,paper@2,
low-slow,cruise] [--settings before,default,w13] [--rounds 3]`` (``NAME@SEED``: the scenario
with its city's seed replaced). Rendering takes about a minute per 600 frames.
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import shutil  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

#: Named tracker settings (keyword arguments of ``track_log``); ``default``: the tracker's own.
SETTINGS = {
    "default": {},
    "before": dict(win_size_px=21, refill_below=1.0, fb_max_level=3),
    "w21-fb1": dict(win_size_px=21, refill_below=0.9, fb_max_level=1),
    "w17-fb1": dict(win_size_px=17, refill_below=0.9, fb_max_level=1),
    "w15-fb1": dict(win_size_px=15, refill_below=0.9, fb_max_level=1),
    "w13": dict(win_size_px=13, refill_below=0.9, fb_max_level=3),
    "w13-fb1": dict(win_size_px=13, refill_below=0.9, fb_max_level=1),
    "w11-fb1": dict(win_size_px=11, refill_below=0.9, fb_max_level=1),
}
QUANTITIES = ("p", "q", "r", "alpha", "beta")


def rendered_log(root, entry):
    """The rendered log of ``entry`` (``NAME`` or ``NAME@SEED``) under ``root``, made once."""
    from vgraph.datasets.scenario import load_scenario
    from vgraph.datasets.simulate import simulate

    log = root / entry / "rendered"
    if not (log / "frames.csv").exists():
        name, _, seed = entry.partition("@")
        sc = load_scenario(name)
        if seed:
            sc = dataclasses.replace(
                sc, environment=dataclasses.replace(sc.environment, seed=int(seed)))
        shutil.rmtree(log, ignore_errors=True)
        simulate(sc, out_dir=log, render=True)
    return log


def tracked_copy(rendered, out, options):
    """``rendered`` copied to ``out`` and tracked with ``options``; returns tracking CPU s."""
    from vgraph.tracker import track_log

    shutil.rmtree(out, ignore_errors=True)
    shutil.copytree(rendered, out)
    (out / "tracks.csv").unlink(missing_ok=True)
    c = time.process_time()
    track_log(out, **options)
    return time.process_time() - c


def scores(log_dir):
    """``{mode: (rms (5,) in deg/s and deg, frames with angles, frames)}`` of J3 and the J3
    smoother on a tracked log."""
    from vgraph.datasets.flightlog import read_log
    from vgraph.evaluate import evaluate
    from vgraph.pipeline import estimate_log
    from vgraph.results import estimates_to_columns

    log = read_log(log_dir)
    out = {}
    for mode in ("frame", "smoother"):
        cols = estimates_to_columns(estimate_log(log, method="j3", mode=mode))
        ev = evaluate(cols, log.truth)
        rms = np.rad2deg([ev[q]["rms"] for q in QUANTITIES])
        out[mode] = (rms, int(np.sum(np.isfinite(cols["alpha_rad"]))), len(cols["t_s"]))
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dir", required=True, help="working directory (renders are kept)")
    ap.add_argument("--scenarios", default="paper,paper@2,low-slow,cruise")
    ap.add_argument("--settings", default="before,default,w13-fb1")
    ap.add_argument("--rounds", type=int, default=3, help="speed rounds (0: none)")
    args = ap.parse_args()
    names = args.settings.split(",")
    unknown = [n for n in names if n not in SETTINGS]
    if unknown:
        raise SystemExit(f"unknown setting(s) {unknown}; known: {sorted(SETTINGS)}")
    root = Path(args.dir)
    entries = args.scenarios.split(",")
    print("RMS: p q r deg/s | alpha beta deg; angles: frames with alpha and beta; CPU: tracking")
    print(f"{'flight':12s} {'setting':9s} {'mode':8s}      p      q      r |  alpha   beta"
          f"   angles  CPU s")
    for entry in entries:
        rendered = rendered_log(root, entry)
        for name in names:
            out = root / entry / name
            cpu = tracked_copy(rendered, out, SETTINGS[name])
            for mode, (rms, n_angles, n) in scores(out).items():
                print(f"{entry:12s} {name:9s} {mode:8s} " + " ".join(f"{x:6.3f}" for x in rms[:3])
                      + " | " + " ".join(f"{x:6.3f}" for x in rms[3:])
                      + f"  {n_angles:4d}/{n:<4d} {cpu:6.1f}", flush=True)
    if args.rounds > 0:
        from vgraph.tracker import track_log

        log = root / entries[0] / names[0]
        n = sum(1 for _ in open(log / "frames.csv")) - 1
        times = {name: [] for name in names}
        for _ in range(args.rounds):
            for name in names:
                c = time.process_time()
                track_log(log, **SETTINGS[name])
                times[name].append(time.process_time() - c)
        base = np.median(times[names[0]])
        print(f"tracking speed on {entries[0]} ({n} frames), CPU medians of {args.rounds} "
              f"rounds in turn:")
        for name in names:
            t = np.median(times[name])
            print(f"  {name:9s} {n / t:7.1f} frames/s  ratio {base / t:.2f}")


if __name__ == "__main__":
    main()
