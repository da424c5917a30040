"""Tracking report: a simulated flight rendered to images, tracked, and estimated from the tracks.

For a scenario (default ``paper``): simulate the flight, render every frame, track the images
with KLT, then print tracks per frame (min/median/max), track lifetimes (median, 90th
percentile, frames and seconds), the track error against the exact projections of the world
points the tracks started on (median, 95th percentile, px), and the RMS errors of per-frame J1,
J2, J3 and the J3 smoother on the tracked features beside those on the simulator's exact
(noise-free) features. Progress goes to stderr, the report to stdout (and ``report.txt`` in the
output directory).

Usage::

    python benchmarks/report_tracking.py [--scenario paper] [--out tracking_out]
        [--max-features 300] [--seconds 20]
"""
import argparse
import sys
import time

from vgraph import tracking_report as tr
from vgraph.cli import number_type


def build_parser():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="paper",
                    help="shipped scenario name or YAML file (default: paper)")
    ap.add_argument("--out", default="tracking_out",
                    help="log directory to write frames and tracks into (default: tracking_out)")
    ap.add_argument("--max-features", type=number_type(int), default=300,
                    help="live tracks the tracker aims for per frame (default: 300)")
    ap.add_argument("--seconds", type=number_type(float), default=None,
                    help="use only the first SECONDS of the flight (default: all of it)")
    return ap


def main(argv=None):
    args = build_parser().parse_args(argv)
    start = time.perf_counter()
    try:
        flight = tr.simulate_tracked_flight(args.scenario, args.out,
                                            max_features=args.max_features,
                                            seconds=args.seconds, progress=True)
    except ValueError as exc:          # bad scenario, too short a flight: one clear message
        print(f"report_tracking: {exc}", file=sys.stderr)
        return 2
    report = tr.tracking_report(flight, args.max_features, progress=True)
    report.wall_s["total"] = time.perf_counter() - start
    text = tr.format_tracking_report(report)
    print(text)
    (flight.out_dir / "report.txt").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
