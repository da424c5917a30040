"""The ``vgraph`` command line: parses arguments and calls the library, nothing more."""
import argparse
import math
import signal
import sys
from collections import Counter

from vgraph import __version__
from vgraph.argtypes import number_type
from vgraph.datasets.observe import NOISE_KINDS
from vgraph.compare import DEFAULT_METHODS as COMPARE_DEFAULTS, METHOD_NAMES as COMPARE_METHODS
from vgraph.frame import ALL_METHODS
from vgraph.pipeline import MODES
from vgraph.flow import FLOW_WINDOWS


class UserError(Exception):
    """A mistake in the command line or its inputs: printed as one line, no traceback."""


_positive_float = number_type(float)
_non_negative_float = number_type(float, allow_zero=True)
_positive_int = number_type(int)
_non_negative_int = number_type(int, allow_zero=True)


def _finite_float(text):
    """An argparse ``type``: any finite number (a time offset may be negative)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"must be finite: {text!r}")
    return value


def build_parser():
    parser = argparse.ArgumentParser(
        prog="vgraph",
        description="Aircraft body rates and wind-axis angles from one camera's optical flow.")
    parser.add_argument("--debug", action="store_true", help="show tracebacks on errors")
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("estimate", help="estimate rates and wind angles from a log's tracks")
    p.add_argument("log", metavar="LOG", nargs="?",
                   help="log directory (camera.yaml, tracks.csv)")
    p.add_argument("--method", choices=ALL_METHODS, default="j3",
                   help="the paper's cost: j1, j2 (per frame only) or j3 (default); mle: the "
                        "per-frame maximum-likelihood solve (per frame only)")
    p.add_argument("--mode", choices=MODES, default="smoother",
                   help="frame: the paper's per-frame solve; smoother (default): offline factor "
                        "graph over the whole log; isam2: incremental; fixed-lag: causal "
                        "sliding window")
    p.add_argument("--lag", type=_positive_float, default=1.0, metavar="SECONDS",
                   help="window of the fixed-lag smoother, s (default 1.0)")
    p.add_argument("--max-features", type=_positive_int, default=None, metavar="N",
                   help="features used per frame (default: the estimator's documented default)")
    p.add_argument("--pixel-noise", type=_positive_float, default=None, metavar="PX",
                   help="assumed pixel noise std of the tracks, px (factor graph)")
    p.add_argument("--chord-lag", type=_non_negative_float, default=None, metavar="SECONDS",
                   help="baseline of the long-baseline chords, s (factor graph; 0: the "
                        "instantaneous graph alone; default 1.5 offline, off in fixed-lag)")
    p.add_argument("--flow-window", type=int, choices=FLOW_WINDOWS, default=3, metavar="N",
                   help="frames per flow derivative from the tracks: 3 (default), the central "
                        "difference; 7, a cubic fitted to 7 positions (less noise; tracks "
                        "need 7 frames)")
    p.add_argument("--config", metavar="FILE.yaml",
                   help="estimator settings (sections graph: GraphParameters, frame: "
                        "FrameOptions); the options above win where given")
    p.add_argument("--print-config", action="store_true",
                   help="print the effective settings as a --config file and exit")
    p.add_argument("--out", metavar="FILE", help="output CSV (default LOG/estimates.csv)")
    p.add_argument("--force", action="store_true",
                   help="overwrite --out even if it is not an estimates file")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("evaluate", help="errors of estimates against truth.csv")
    p.add_argument("log", metavar="LOG")
    p.add_argument("estimates_arg", metavar="ESTIMATES", nargs="?",
                   help="estimates CSV, as --estimates")
    p.add_argument("--estimates", metavar="FILE",
                   help="estimates CSV (default LOG/estimates.csv)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object keyed p, q, r, alpha, beta instead of the table")
    p.add_argument("--csv", metavar="FILE",
                   help="also write the statistics as CSV, one row per quantity (and segment)")
    p.add_argument("--plot", metavar="FILE",
                   help="also write a PNG of the errors against time with the 3-sigma band")
    p.add_argument("--segments", type=_positive_float, metavar="SECONDS",
                   help="also give the statistics over consecutive segments this long, s")
    p.add_argument("--t-offset", type=_finite_float, default=0.0, metavar="S",
                   help="added to the estimate times before comparing, s (default 0)")
    p.add_argument("--time-tolerance", type=_non_negative_float, default=None, metavar="S",
                   help="largest distance from an estimate to a truth sample, s (default: "
                        "any time within the truth span)")

    p = sub.add_parser("align", help="camera-to-truth time offset, by cross-correlating the "
                                     "estimated and reference rates")
    p.add_argument("log", metavar="LOG", help="log directory with truth.csv")
    p.add_argument("estimates", metavar="ESTIMATES", nargs="?",
                   help="estimates CSV (default LOG/estimates.csv)")
    p.add_argument("--max-offset", type=_positive_float, default=0.5, metavar="S",
                   help="offsets searched: -S to +S, s (default 0.5)")
    p.add_argument("--json", action="store_true",
                   help="print a JSON object (offset_s, sigma_s, correlation, n_frames, "
                        "step_s, max_offset_s)")

    p = sub.add_parser("compare", help="every estimator and an OpenCV five-point peer on one "
                                       "log, scored against its truth")
    p.add_argument("log", metavar="LOG", help="log directory with truth.csv")
    p.add_argument("--methods", metavar="NAME", nargs="+", default=None,
                   help=f"which to run, of: {' '.join(COMPARE_METHODS)} "
                        f"(default: {' '.join(COMPARE_DEFAULTS)})")
    p.add_argument("--out", metavar="DIR",
                   help="also write compare.csv and the figures (estimates over the truth) "
                        "into DIR")
    p.add_argument("--quiet", action="store_true", help="no progress messages")

    p = sub.add_parser("simulate", help="fly a scenario and write a log")
    p.add_argument("--scenario", default="paper", help="shipped name or YAML file (default paper)")
    p.add_argument("--noise-px", type=_non_negative_float, default=0.0, metavar="PX",
                   help="pixel noise: half-width (uniform) or std (gaussian), px")
    p.add_argument("--noise", choices=NOISE_KINDS, default="uniform")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--render", action="store_true",
                   help="also render the flight to frames/ (for vgraph track)")
    p.add_argument("--out", required=True, metavar="LOG", help="log directory to write")
    p.add_argument("--force", action="store_true",
                   help="replace an existing log in --out (its frames/, tracks, estimates)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("suite", help="estimators x suite scenarios x noise seeds (Monte Carlo) "
                                     "on Dask, into DIR/results.csv and DIR/summary.md")
    p.add_argument("--quick", action="store_true",
                   help="the quick suite: its few entries, 2 seeds, 2 s logs")
    p.add_argument("--seeds", type=_positive_int, default=None, metavar="N",
                   help="seeds 0..N-1 per entry (default 3; 2 with --quick)")
    p.add_argument("--scenarios", metavar="NAME", nargs="+", default=None,
                   help="suite entries: shipped names (vgraph suite --list) or entry files "
                        "(default: all, or the quick ones)")
    p.add_argument("--estimators", metavar="NAME", nargs="+", default=None,
                   help="of: j1 j2 j3 smoother isam2 fixed-lag five-point five-point-lmeds "
                        "(default: all but five-point-lmeds; with --quick j2 j3 smoother "
                        "fixed-lag five-point)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="a running Dask scheduler, tcp://HOST:PORT (default: a local cluster)")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="worker processes of the local cluster (default: the CPU count)")
    p.add_argument("--serial", action="store_true",
                   help="run in this process, without Dask (debugging)")
    p.add_argument("--list", action="store_true", help="list the shipped entries and exit")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="results directory; runs already in DIR/results.csv are skipped")
    p.add_argument("--quiet", action="store_true", help="no progress messages")

    sub.add_parser("scenarios", help="list the shipped scenarios")

    p = sub.add_parser("demo", help="the paper's Section V on the built-in paper scenario")
    p.add_argument("--out", default="demo_out", metavar="DIR",
                   help="directory for logs, tables and figures (default demo_out)")
    p.add_argument("--seeds", type=_non_negative_int, default=None, metavar="N",
                   help="noise seeds of the Monte Carlo Table 2, run into DIR/monte_carlo "
                        "(default 20; 0: none); finished runs there are skipped")
    p.add_argument("--workers", type=_positive_int, default=None, metavar="N",
                   help="worker processes of the Monte Carlo's local Dask cluster "
                        "(default: the machine's cores)")
    p.add_argument("--serial", action="store_true",
                   help="the Monte Carlo in this process, without Dask")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("track", help="track features in a log's frames/ into tracks.csv")
    p.add_argument("log", metavar="LOG")
    p.add_argument("--max-features", type=_positive_int, default=None, metavar="N",
                   help="live tracks aimed for per frame (default 300)")
    p.add_argument("--window", type=_positive_int, default=None, metavar="PX",
                   help="Lucas-Kanade window side, px (default 17)")
    p.add_argument("--levels", type=_non_negative_int, default=None, metavar="N",
                   help="pyramid levels above the full image (default 3)")
    p.add_argument("--fb-threshold", type=_positive_float, default=None, metavar="PX",
                   help="largest forward-backward round-trip error kept, px (default 0.5)")
    p.add_argument("--min-ncc", type=_finite_float, default=None, metavar="X",
                   help="least patch correlation between frames, -1 to 1 (default 0.9)")
    p.add_argument("--min-distance", type=_positive_float, default=None, metavar="PX",
                   help="least spacing of new corners, px (default 10)")
    p.add_argument("--refill-below", type=_finite_float, default=None, metavar="F",
                   help="look for new corners once the tracks fall below this fraction of the "
                        "count after the last top-up, 0 to 1 (default 0.9; 1: every frame)")
    p.add_argument("--fb-levels", type=_non_negative_int, default=None, metavar="N",
                   help="pyramid levels of the backward (checking) pass (default: --levels)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("import-euroc", help="turn a EuRoC/ASL or TUM-VI recording into a log")
    p.add_argument("path", metavar="PATH", help="recording folder (holding mav0/)")
    p.add_argument("--camera", default="cam0", metavar="CAM",
                   help="camera folder under mav0 (default cam0)")
    p.add_argument("--imu", default="imu0", metavar="IMU",
                   help="IMU folder under mav0 (default imu0)")
    p.add_argument("--link", action="store_true",
                   help="symlink the images instead of copying them")
    p.add_argument("--gyro-window", type=_non_negative_float, default=0.0, metavar="S",
                   help="truth rates: the gyro's mean over S seconds centred on each frame "
                        "(default 0: interpolated at the frame time)")
    gt = p.add_mutually_exclusive_group()
    gt.add_argument("--groundtruth", default=None, metavar="NAME",
                    help="ground-truth folder under mav0, used where present (default "
                         "state_groundtruth_estimate0): gyro bias, velocity direction")
    gt.add_argument("--no-groundtruth", action="store_true",
                    help="ignore the ground truth: raw gyro, no velocity direction")
    p.add_argument("--keep-gyro-bias", action="store_true",
                   help="do not subtract the ground truth's gyro bias")
    p.add_argument("--min-speed", type=_non_negative_float, default=None, metavar="M/S",
                   help="frames slower than this get no velocity direction in truth "
                        "(default 0.2)")
    p.add_argument("--out", required=True, metavar="LOG")
    p.add_argument("--force", action="store_true",
                   help="replace an existing log in --out (its frames/, tracks, estimates)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")

    p = sub.add_parser("import-video", help="turn a video or an image folder and a calibration "
                                            "file into a log")
    p.add_argument("path", metavar="PATH", help="video file, or folder of images")
    p.add_argument("--calib", required=True, metavar="FILE",
                   help="calibration: OpenCV FileStorage YAML/XML (camera_matrix, ...), Kalibr "
                        "camchain, or a vgraph camera.yaml")
    times = p.add_mutually_exclusive_group()
    times.add_argument("--fps", type=_positive_float, metavar="N",
                       help="frame rate, frames/s (default for a video: the container's)")
    times.add_argument("--timestamps", metavar="FILE",
                       help="frame times: one per line in seconds, or EuRoC rows "
                            "timestamp_ns,filename")
    p.add_argument("--frame-format", choices=("pgm", "png"), default="pgm",
                   help="how a video's decoded frames are stored in frames/: pgm (default; "
                        "uncompressed, fastest) or png (about 0.3 times the disk, slower)")
    _add_import_options(p, "camera mount: nose, down, right, left or tail, or R_body_camera as 9 "
                           "numbers row by row, r11,r12,...,r33 (default: the calibration's, "
                           "Kalibr T_cam_imu or camera.yaml, else nose)")

    p = sub.add_parser("import-ulog", help="turn a PX4 flight log (ULog) into truth.csv: rates, "
                                           "vane alpha/beta; with --video, also its frames on "
                                           "the flight computer's clock")
    p.add_argument("path", metavar="FILE.ulg", help="PX4 ULog file")
    p.add_argument("--video", metavar="PATH",
                   help="the flight's video file or image folder; its frames take the ULog's "
                        "camera_capture/camera_trigger times (needs --calib)")
    p.add_argument("--calib", metavar="FILE",
                   help="the video's calibration: OpenCV FileStorage YAML/XML, Kalibr "
                        "camchain, or a vgraph camera.yaml")
    _add_import_options(p, "camera mount, as for import-video (default: the calibration's, "
                           "else nose)")

    p = sub.add_parser("import-bag", help="turn a ROS 1 or ROS 2 bag's camera images (and its "
                                          "gyro, as rate truth) into a log")
    p.add_argument("path", metavar="BAG", help="ROS 1 .bag file or ROS 2 bag folder")
    p.add_argument("--image-topic", required=True, metavar="T",
                   help="sensor_msgs/Image (mono8, rgb8, bgr8, ...) or CompressedImage topic")
    p.add_argument("--imu-topic", metavar="T",
                   help="sensor_msgs/Imu topic: its gyro becomes truth.csv")
    p.add_argument("--calib", metavar="FILE",
                   help="calibration: OpenCV FileStorage YAML/XML, Kalibr camchain (its "
                        "T_cam_imu also turns the gyro into body axes) or a vgraph "
                        "camera.yaml (default: the bag's CameraInfo)")
    p.add_argument("--R-body-imu", dest="imu_axes", metavar="AXES",
                   help="the gyro's axes where no Kalibr T_cam_imu gives them: frd (x nose, "
                        "y right wing, z down; the default), flu (ROS REP 103: x forward, "
                        "y left, z up), or R_body_imu as r11,...,r33")
    _add_import_options(p, "camera mount, as for import-video (default: the calibration's, "
                           "else nose)")
    return parser


def _add_import_options(p, mount_help):
    """The options every recording importer shares: the mount, the Kalibr camera, the output
    log and how it is written."""
    p.add_argument("--mount", metavar="NAME", help=mount_help)
    p.add_argument("--camera", default="cam0", metavar="CAM",
                   help="camera of a Kalibr camchain (default cam0)")
    p.add_argument("--out", required=True, metavar="LOG")
    p.add_argument("--force", action="store_true",
                   help="replace an existing log in --out (its frames/, tracks, estimates)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def _cmd_estimate(args):
    from vgraph.datasets.flightlog import check_estimates_output, read_log, write_estimates
    from vgraph.pipeline import estimate_log
    from vgraph.results import estimates_to_columns
    from pathlib import Path

    if args.method != "j3" and args.mode != "frame":
        raise UserError(f"--method {args.method} is a per-frame solve: use it with --mode frame "
                        "(the factor graph is built on J3)")
    config = None
    if args.config or args.print_config:
        from vgraph.config import EstimateConfig, format_config, load_config

        config = load_config(args.config) if args.config else EstimateConfig()
    if args.print_config:
        print(format_config(config, graph_max_features=args.max_features,
                            graph_pixel_noise_px=args.pixel_noise,
                            graph_chord_lag_s=args.chord_lag,
                            frame_max_features=args.max_features), end="")
        return
    if args.log is None:
        raise UserError("estimate needs a LOG directory (or --print-config)")
    out = Path(args.out) if args.out else Path(args.log) / "estimates.csv"
    check_estimates_output(out, args.log, force=args.force)     # before the work
    log = read_log(args.log)
    options = dict(method=args.method, mode=args.mode, lag_s=args.lag,
                   max_features=args.max_features, pixel_noise_px=args.pixel_noise,
                   chord_lag_s=args.chord_lag, progress=not args.quiet)
    if config is None:
        # a long run writes what it has now and then (a valid prefix)
        estimates = estimate_log(log, flow_window=args.flow_window, **options,
                                 checkpoint=lambda est: write_estimates(
                                     out, estimates_to_columns(est)))
    else:
        from vgraph.config import estimate_flows_with_config
        from vgraph.flow import log_flows

        estimates = estimate_flows_with_config(log_flows(log, args.flow_window), log.camera,
                                               config, **options)
    write_estimates(out, estimates_to_columns(estimates))
    counts = Counter(e.status for e in estimates)
    detail = ", ".join(f"{n} {status}" for status, n in sorted(counts.items()))
    print(f"wrote {out}: {len(estimates)} frames ({detail})")


def _cmd_evaluate(args):
    from pathlib import Path
    from vgraph.datasets.flightlog import read_estimates, read_truth
    from vgraph import evaluate as ev

    if args.estimates_arg and args.estimates:
        raise UserError("give the estimates once: as ESTIMATES or as --estimates")
    truth_path = Path(args.log) / "truth.csv"
    if not truth_path.exists():
        raise UserError(f"{truth_path}: no truth to evaluate against")
    est_name = args.estimates or args.estimates_arg
    est_path = Path(est_name) if est_name else Path(args.log) / "estimates.csv"
    if not est_path.exists():
        raise UserError(f"{est_path}: no such file (run 'vgraph estimate {args.log}' first)")
    files, folders = ev.log_inputs(args.log)
    if args.csv and args.plot and Path(args.csv).resolve() == Path(args.plot).resolve():
        raise UserError(f"--csv and --plot name the same file {args.csv}")
    for path, kind in ((args.csv, "csv"), (args.plot, "png")):
        if path:
            ev.check_report_output(path, files + [est_path], kind, folders)  # before the work
    pairs = ev.associate(read_estimates(est_path), read_truth(truth_path),
                         t_offset_s=args.t_offset, time_tolerance_s=args.time_tolerance)
    result = ev.summarize(pairs)
    segments = ev.summarize_segments(pairs, args.segments) if args.segments else None
    if args.json:
        print(ev.evaluation_json(result, segments))
    else:
        print(ev.format_evaluation(result, title=f"{est_path} against {truth_path}"))
        if segments:
            print()
            print(ev.format_segments(segments))
    # Reports go to stderr under --json, so stdout stays one JSON object.
    say = sys.stderr if args.json else sys.stdout
    if args.csv:
        ev.write_evaluation_csv(args.csv, result, segments, span_s=pairs["truth_span_s"])
        print(f"wrote {args.csv}", file=say)
    if args.plot:
        ev.plot_errors(pairs, args.plot, title=f"{est_path}: errors against truth")
        print(f"wrote {args.plot}", file=say)


def _cmd_align(args):
    import json
    from pathlib import Path
    from vgraph.align import align, format_alignment
    from vgraph.datasets.flightlog import read_estimates, read_truth

    truth_path = Path(args.log) / "truth.csv"
    if not truth_path.exists():
        raise UserError(f"{truth_path}: no truth to align against")
    est_path = Path(args.estimates) if args.estimates else Path(args.log) / "estimates.csv"
    if not est_path.exists():
        raise UserError(f"{est_path}: no such file (run 'vgraph estimate {args.log}' first)")
    try:
        result = align(read_estimates(est_path), read_truth(truth_path),
                       max_offset_s=args.max_offset)
    except ValueError as exc:
        raise UserError(f"{est_path} against {truth_path}: {exc}") from None
    if args.json:
        print(json.dumps({"offset_s": result.offset_s, "sigma_s": result.sigma_s,
                          "correlation": result.correlation, "n_frames": result.n_frames,
                          "step_s": result.step_s, "max_offset_s": result.max_offset_s}))
    else:
        print(format_alignment(result, args.log))


def _cmd_compare(args):
    from pathlib import Path
    from vgraph import compare as cmp
    from vgraph.datasets.flightlog import read_log

    methods = tuple(args.methods) if args.methods else cmp.DEFAULT_METHODS
    unknown = [m for m in methods if m not in cmp.METHOD_NAMES]
    if unknown:
        raise UserError(f"--methods: unknown {', '.join(unknown)} (known: "
                        f"{', '.join(cmp.METHOD_NAMES)})")
    if not (Path(args.log) / "truth.csv").exists():
        raise UserError(f"{Path(args.log) / 'truth.csv'}: no truth to compare against")
    if args.out:
        cmp.check_comparison_output(args.out, args.log)     # before the work
    log = read_log(args.log)
    results = cmp.compare(log, methods, progress=not args.quiet)
    print(cmp.format_comparison(results))
    if args.out:
        for path in cmp.write_comparison(args.out, log, results):
            print(f"wrote {path}")


def _cmd_simulate(args):
    from vgraph.datasets.simulate import simulate

    log = simulate(args.scenario, noise_px=args.noise_px, noise=args.noise, seed=args.seed,
                   out_dir=args.out, render=args.render, progress=not args.quiet,
                   force=args.force)
    print(f"wrote {args.out}")
    return log


def _interrupt(signum, frame):
    raise KeyboardInterrupt


def _cmd_suite(args):
    from vgraph import suite

    if args.list:
        for entry in suite.load_suite():
            print(f"{entry.name:18s} {'quick ' if entry.quick else '      '}{entry.summary}")
        return
    if args.out is None:
        raise UserError("suite needs --out DIR (or --list)")
    if args.scheduler and (args.workers or args.serial):
        raise UserError("--scheduler uses the cluster's workers: drop --workers/--serial")
    if args.workers and args.serial:
        raise UserError("--serial runs in this process: drop --workers")
    estimators = tuple(args.estimators) if args.estimators else suite.default_estimators(
        args.quick)
    unknown = [e for e in estimators if e not in suite.estimator_names()]
    if unknown:
        raise UserError(f"--estimators: unknown {', '.join(unknown)} (known: "
                        f"{', '.join(suite.estimator_names())})")
    entries = suite.load_suite(args.scenarios, quick=args.quick)
    seeds = range(args.seeds if args.seeds else (2 if args.quick else 3))
    # `kill` (SIGTERM) stops the suite as Ctrl-C does: the cluster is closed, results.csv
    # holds the runs finished so far.
    signal.signal(signal.SIGTERM, _interrupt)
    rows, counts = suite.run_suite(entries, seeds, estimators, args.out, quick=args.quick,
                                   dispatch="serial" if args.serial else None,
                                   workers=args.workers, scheduler=args.scheduler,
                                   progress=not args.quiet)
    print(f"{counts['runs']} runs: {counts['skipped']} already done, {counts['ran']} ran, "
          f"{counts['failed']} failed; wrote {args.out}/results.csv and {args.out}/summary.md")


def _cmd_scenarios(args):
    from vgraph.datasets.scenario import list_scenarios

    for name, summary in list_scenarios():
        print(f"{name:12s} {summary}")


def _cmd_demo(args):
    from vgraph.demo import MONTE_CARLO_SEEDS, run_demo

    if args.workers and args.serial:
        raise UserError("--serial runs in this process: drop --workers")
    seeds = MONTE_CARLO_SEEDS if args.seeds is None else args.seeds
    run_demo(args.out, progress=not args.quiet, seeds=seeds,
             dispatch="serial" if args.serial else None, workers=args.workers)


def _cmd_track(args):
    from vgraph.tracker import track_log

    import numpy as np

    options = {"max_features": args.max_features, "win_size_px": args.window,
               "max_level": args.levels, "fb_threshold_px": args.fb_threshold,
               "min_ncc": args.min_ncc, "min_distance_px": args.min_distance,
               "refill_below": args.refill_below, "fb_max_level": args.fb_levels}
    tracks = track_log(args.log, progress=not args.quiet,
                       **{k: v for k, v in options.items() if v is not None})
    n_frames = len(np.unique(tracks["frame"]))
    print(f"wrote {args.log}/tracks.csv: {len(np.unique(tracks['track_id']))} tracks, "
          f"{len(tracks['frame']) / max(n_frames, 1):.0f} per frame on average")


def _cmd_import_euroc(args):
    from vgraph.datasets import euroc

    gt = None if args.no_groundtruth else (args.groundtruth or euroc.GROUNDTRUTH)
    result = euroc.import_euroc(
        args.path, args.out, camera=args.camera, imu=args.imu, link=args.link,
        gyro_window_s=args.gyro_window, groundtruth=gt,
        subtract_gyro_bias=not args.keep_gyro_bias,
        min_speed_m_s=euroc.MIN_SPEED_M_S if args.min_speed is None else args.min_speed,
        progress=not args.quiet, force=args.force)
    n = len(result.frames["frame"])
    truth = "gyro" + (" (ground truth's bias subtracted)" if result.bias_subtracted else "")
    if euroc.TRUTH_DIRECTION_COLUMNS[0] in result.truth:
        truth += f", velocity direction at {result.n_direction} of {n} frames"
    print(f"wrote {args.out}: {n} frames ({result.camera.lens} camera"
          f"{f', {result.n_dropped} outside the gyro dropped' if result.n_dropped else ''}); "
          f"truth: {truth}")


def _cmd_import_video(args):
    from vgraph.datasets.video import import_video

    result = import_video(args.path, args.calib, args.out, fps=args.fps,
                          timestamps=args.timestamps, mount=args.mount, camera=args.camera,
                          force=args.force, progress=not args.quiet,
                          frame_format=args.frame_format)
    times = {"fps": f"{result.fps:g} frames/s", "container": f"{result.fps:g} frames/s (the "
             "video's)", "timestamps": args.timestamps}[result.time_source]
    print(f"wrote {args.out}: {len(result.frames['frame'])} frames, times from {times}, "
          f"{result.calibration_format} calibration, mount from {result.mount}")


def _cmd_import_ulog(args):
    from vgraph.datasets.ulog import import_ulog

    r = import_ulog(args.path, args.out, video=args.video, calib=args.calib, mount=args.mount,
                    camera=args.camera, force=args.force, progress=not args.quiet)
    rates = r.rate_source + (f" less {r.bias_source}'s gyro bias" if r.bias_source else "")
    winds = f", alpha/beta from {' and '.join(r.wind_sources)}" if r.wind_sources else \
        ", no vanes (no alpha/beta)"
    dropped = f" ({r.n_truth_dropped} samples left out)" if r.n_truth_dropped else ""
    print(f"truth: {len(r.truth['t_s'])} rows, rates from {rates}{winds}{dropped}")
    if r.frame_times_s is not None:
        filled = f", {r.n_seq_filled} missing from the log interpolated" if r.n_seq_filled \
            else ""
        print(f"camera: {len(r.frame_times_s)} frames from {r.camera_source}{filled}; t_s = 0 "
              f"at the first (boot clock {r.t0_us} us)")
    else:
        print(f"camera: no camera_capture or camera_trigger; t_s = 0 at the log's start "
              f"({r.t0_us} us)")
    if r.video is None:
        print(f"wrote {args.out}/truth.csv only (no --video): import the video with "
              f"'vgraph import-video', then 'vgraph evaluate {args.out} ESTIMATES'")
    else:
        print(f"wrote {args.out}: {len(r.video.frames['frame'])} frames, truth.csv, "
              f"{r.video.calibration_format} calibration, mount from {r.video.mount}")


def _cmd_import_bag(args):
    from vgraph.datasets.rosbag import import_bag

    r = import_bag(args.path, args.image_topic, args.out, imu_topic=args.imu_topic,
                   calib=args.calib, mount=args.mount, camera=args.camera, force=args.force,
                   progress=not args.quiet, imu_axes=args.imu_axes)
    times = "header stamps" if r.time_source == "header" else "the bag's receive times " \
        "(the images' header stamps are 0)"
    print(f"ROS {r.ros_version} bag: {len(r.frames['frame'])} frames "
          f"({r.image_type.split('/')[-1]}), times from {times}, {r.calibration} calibration, "
          f"mount from {r.mount}")
    if r.truth is not None:
        axes = {"kalibr T_cam_imu": "rotated into body axes by Kalibr's T_cam_imu",
                "taken as body": "the IMU's axes taken as the body's (x nose, y right wing, z "
                                 "down; --R-body-imu flu for ROS REP 103 axes)",
                "frd": "the IMU's axes the body's (--R-body-imu frd)",
                "flu": "rotated from ROS REP 103 axes (x forward, y left, z up) into body axes",
                "option": "rotated into body axes by --R-body-imu"}[r.imu_axes]
        dropped = f", {r.n_imu_dropped} samples left out" if r.n_imu_dropped else ""
        print(f"truth: {len(r.truth['t_s'])} gyro samples from {args.imu_topic}, {axes}"
              f"{dropped}")
    print(f"wrote {args.out}" + ("" if r.truth is not None else " (no --imu-topic: no truth)"))


COMMANDS = {"estimate": _cmd_estimate, "evaluate": _cmd_evaluate, "align": _cmd_align,
            "compare": _cmd_compare, "simulate": _cmd_simulate, "suite": _cmd_suite,
            "scenarios": _cmd_scenarios, "demo": _cmd_demo, "track": _cmd_track,
            "import-euroc": _cmd_import_euroc, "import-video": _cmd_import_video,
            "import-ulog": _cmd_import_ulog, "import-bag": _cmd_import_bag}


def main(argv=None):
    args = build_parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except KeyboardInterrupt:
        print("vgraph: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # Output piped into e.g. `head`: the reader left, nothing to report.
        sys.stderr.close()
        return 0
    except (UserError, ValueError, OSError) as exc:
        # Library errors for bad input (LogFormatError, scenario errors) are ValueErrors that
        # already name the file and the problem.
        if args.debug:
            raise
        print(f"vgraph: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
