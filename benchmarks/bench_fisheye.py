"""The paper flight through an equidistant (fisheye) lens: the smoother's rates RMS.

The ``paper`` scenario is flown with its camera replaced by a fisheye (``lens: equidistant``,
640 x 480, ``--hfov`` deg of the ideal equidistant lens, ``k1..k4`` = :data:`K4`; its image
corners are 72 deg off the axis at 120 deg) and, for comparison, with the paper's 60 deg pinhole.
The simulator's tracks get ``--noise`` px of uniform pixel noise (seed ``--seed``); with
``--render`` the fisheye flight is also rendered and tracked by KLT
(``benchmarks/tracked_flight.py``) into ``--out``. Each log is estimated by the default J3
smoother and scored against its truth: RMS of p, q, r (deg/s) and alpha, beta (deg), frames
with rates / angles, CPU seconds; and whether the rates meet the issue's target (RMS <= 0.5
deg/s on a fisheye flight).

Usage::

    python benchmarks/bench_fisheye.py [--seconds 20] [--noise 0.5] [--seed 1] [--hfov 120]
        [--render --out DIR]
"""
import argparse
import sys
import time
from pathlib import Path

import numpy as np
import yaml

from vgraph.argtypes import number_type

#: The fisheye's distortion, k1 k2 k3 k4 (mild, as a real equidistant lens's fit).
K4 = [0.031, -0.0062, 0.0011, -0.00017]
#: The issue's target for the rates of a fisheye flight, deg/s.
TARGET_RATES_RMS_DEG_S = 0.5
QUANTITIES = ("p", "q", "r", "alpha", "beta")


def paper_scenario(camera_update=None, seconds=None):
    """The shipped ``paper`` scenario with its camera mapping updated, optionally cut short."""
    from vgraph.datasets.scenario import load_scenario, scenario_from_dict

    data = yaml.safe_load(open(load_scenario("paper").source))
    data["camera"].update(camera_update or {})
    if seconds is not None:
        kept = [s for s in data["maneuver"] if s["until_s"] < seconds]
        data["maneuver"] = kept + [dict(data["maneuver"][len(kept)], until_s=float(seconds))]
    name = "paper-fisheye" if camera_update else "paper"
    return scenario_from_dict(data, source=name)


def score(log):
    """Estimate a log with the default smoother; RMS per quantity, frame counts, CPU s."""
    import vgraph

    start = time.process_time()
    est = vgraph.estimate(log, mode="smoother")
    cpu = time.process_time() - start
    result = vgraph.evaluate(log, est)
    return result, cpu


def row(label, result, cpu):
    rms = [np.rad2deg(result[q]["rms"]) for q in QUANTITIES]
    frames = f"{result['p']['n']}/{result['alpha']['n']}"
    rates_ok = max(rms[:3]) <= TARGET_RATES_RMS_DEG_S
    return (f"{label:30s}" + "".join(f"{x:8.3f}" for x in rms) + f"{frames:>10s}{cpu:9.1f}"
            + f"   {'PASS' if rates_ok else 'FAIL'}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=number_type(float), default=None,
                    help="fly only the first SECONDS of the flight (default: all 20 s)")
    ap.add_argument("--noise", type=number_type(float, allow_zero=True), default=0.5,
                    help="uniform pixel noise half-width of the simulated tracks, px")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--hfov", type=number_type(float), default=120.0,
                    help="horizontal field of the ideal equidistant lens, deg")
    ap.add_argument("--render", action="store_true",
                    help="also render the fisheye flight and track it (needs --out)")
    ap.add_argument("--out", type=Path, default=None, help="log directory of --render")
    args = ap.parse_args(argv)
    if args.render and args.out is None:
        ap.error("--render needs --out DIR")

    from vgraph.datasets.simulate import simulate_logs

    fisheye = paper_scenario({"lens": "equidistant", "hfov_deg": args.hfov, "distortion": K4},
                             args.seconds)
    pinhole = paper_scenario(None, args.seconds)
    cam = fisheye.camera
    print(f"fisheye: {cam.width} x {cam.height}, f {cam.fx:.1f} px, k {K4}, image corners "
          f"{np.rad2deg(cam.image_ray_angle_rad()):.1f} deg off the axis; "
          f"{args.noise:g} px uniform noise, seed {args.seed}")
    print("J3 smoother, RMS error: p, q, r deg/s; alpha, beta deg; frames with rates/angles; CPU s;"
          f" rates <= {TARGET_RATES_RMS_DEG_S} deg/s")
    print(f"{'log':30s}" + "".join(f"{q:>8s}" for q in QUANTITIES) + f"{'frames':>10s}"
          f"{'CPU s':>9s}")
    rows = []
    for label, sc in ((f"fisheye {args.hfov:g} deg, simulated", fisheye),
                      ("pinhole 60 deg, simulated", pinhole)):
        _, (log,) = simulate_logs(sc, noise_levels_px=(args.noise,), seed=args.seed)
        result, cpu = score(log)
        rows.append(row(label, result, cpu))
        print(rows[-1], flush=True)
    if args.render:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from tracked_flight import simulate_tracked_flight

        start = time.perf_counter()
        flight = simulate_tracked_flight(fisheye, args.out, seconds=args.seconds)
        wall = time.perf_counter() - start
        result, cpu = score(flight.tracked)
        print(row(f"fisheye {args.hfov:g} deg, rendered+KLT", result, cpu), flush=True)
        print(f"render + track wall s: {wall:.0f} "
              f"({', '.join(f'{k} {v:.0f}' for k, v in flight.wall_s.items())})")


if __name__ == "__main__":
    main()
