"""Video import + tracking speed and memory on one core, and MP4 against PNG frames.

The paper flight (or its first ``--seconds``) is simulated and rendered at 640 x 480 once, the
frames encoded with an OpenCV calibration file: by default as H.264 in .mp4 (libx264 through
PyAV, ``pip install -e '.[bench]'``, at x264's default quality, CRF 23: what FFmpeg, phones and
most cameras write), or by ``cv2.VideoWriter`` (mp4v, MJPG, VP90, FFV1; mp4v is the only MP4
encoder this opencv-python-headless has, at a fixed bitrate of about 6 KB a frame), then:

1. speed: ``import_video`` (decode + grey frame write, ``--frame-format``) and ``track_log``
   (frame read + KLT) on the video, each timed ``--repeats`` times in this one process with
   OpenCV on one thread; the medians are printed as frames/s of wall and of CPU time, and the
   issue's target (import + track >= 60 frames/s of CPU time) as PASS or FAIL;
2. memory: peak RSS (``VmHWM``) of a fresh process importing and tracking a video of 60 and
   of 360 frames (the rendered frames played forwards, then backwards, as often as needed);
   PASS if the longer one's peak is within 10 % of the shorter one's;
3. accuracy: ``track`` + ``estimate`` (smoother) on the imported video's frames and on the
   rendered PNG frames themselves, rates RMS against the truth, and their ratio; PASS if the
   ratio (p, q, r together) is at most 1.3.

Usage: ``python benchmarks/bench_video.py [--seconds 20] [--repeats 3] [--dir DIR]
[--scenario paper --seed N] [--codec h264|mp4v|MJPG|VP90|FFV1] [--crf N]
[--frame-format pgm|png]
[--max-features N --window PX --levels N --refill-below F --fb-levels N] [--flow-window 3|7]``
(the tracker's settings, default its defaults; the estimate's frames per flow derivative). A ``--dir`` that already holds the rendered flight (``png/``)
is reused (whatever ``--scenario`` and ``--seconds`` say).
"""
import os

for _v in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

RATES = ("p", "q", "r")
#: Encoders this opencv-python-headless's FFmpeg writes, and their containers (FFV1 is
#: lossless; MJPG in .mp4 loses 1.35 grey levels, mp4v 2.4, VP90 2.1; no H.264, HEVC
#: or AV1 encoder is built in; VideoWriter's quality property and OPENCV_FFMPEG_WRITER_OPTIONS
#: change nothing for these).
CODECS = {"mp4v": ".mp4", "MJPG": ".mp4", "FFV1": ".mp4", "VP90": ".webm", "h264": ".mp4"}
#: x264's own default constant rate factor (lower is better quality; 18 is near lossless).
DEFAULT_CRF = 23
#: Issue 10's targets.
TARGET_FRAMES_PER_S = 60.0
TARGET_RMS_RATIO = 1.3
MEMORY_FRAMES = (60, 360)
MEMORY_GROWTH = 1.10


def load_flight(name, seed):
    """A shipped scenario, with its city's seed replaced if ``seed`` is given."""
    import dataclasses

    from vgraph.datasets.scenario import load_scenario

    sc = load_scenario(name)
    if seed is not None:
        sc = dataclasses.replace(sc, environment=dataclasses.replace(sc.environment, seed=seed))
    return sc


def render_flight(root, seconds, name="paper", seed=None):
    """Simulate and render a scenario's first ``seconds``; returns the PNG log."""
    from vgraph.datasets.flightlog import write_log
    from vgraph.datasets.render import render_frames
    from vgraph.datasets.simulate import log_from_scene, simulate_scene

    sys.path.insert(0, str(Path(__file__).parent))
    from tracked_flight import first_seconds

    sc = load_flight(name, seed)
    truth, city, obs = simulate_scene(sc)
    truth, obs = first_seconds(truth, obs, seconds)
    log = log_from_scene(sc, truth, obs)
    png = root / "png"
    write_log(png, sc.camera, log.tracks, truth)
    render_frames(sc.camera, city, truth, png)
    return png, sc.camera, float(sc.fps)


def write_video(png, camera, fps, path, codec="h264", n=None, crf=DEFAULT_CRF):
    """Encode the rendered frames (or ``n`` of them, played forwards then backwards)."""
    from vgraph.datasets.flightlog import read_frames

    files = list(read_frames(png / "frames.csv")["file"])
    if n is not None:
        bounce = files + files[-2:0:-1]
        files = [bounce[k % len(bounce)] for k in range(n)]
    if codec == "h264":
        return _write_h264(png, files, camera, fps, path, crf)
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*codec), fps,
                        (camera.width, camera.height))
    if not w.isOpened():
        raise SystemExit(f"cv2.VideoWriter cannot write {codec} to {path}")
    for f in files:
        w.write(cv2.cvtColor(cv2.imread(str(png / f), cv2.IMREAD_GRAYSCALE), cv2.COLOR_GRAY2BGR))
    w.release()
    return len(files)


def _write_h264(png, files, camera, fps, path, crf):
    """H.264 (libx264, yuv420p, preset medium) in .mp4 through PyAV."""
    from fractions import Fraction

    try:
        import av
    except ImportError:
        raise SystemExit("--codec h264 needs PyAV: pip install -e '.[bench]' (or --codec mp4v)")
    with av.open(str(path), "w") as out:
        stream = out.add_stream("libx264", rate=Fraction(fps).limit_denominator(1001),
                                options={"crf": str(crf), "preset": "medium"})
        stream.width, stream.height, stream.pix_fmt = camera.width, camera.height, "yuv420p"
        for f in files:
            grey = cv2.imread(str(png / f), cv2.IMREAD_GRAYSCALE)
            out.mux(stream.encode(av.VideoFrame.from_ndarray(grey, format="gray")))
        out.mux(stream.encode())
    return len(files)


def codec_loss(png, video):
    """Mean absolute grey-level difference between the decoded video and the rendered frames."""
    from vgraph.datasets.flightlog import read_frames

    cap = cv2.VideoCapture(str(video), cv2.CAP_FFMPEG)
    diffs = []
    for f in read_frames(png / "frames.csv")["file"]:
        ok, img = cap.read()
        if not ok:
            break
        grey = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY).astype(float)
        diffs.append(np.mean(np.abs(grey - cv2.imread(str(png / f), cv2.IMREAD_GRAYSCALE))))
    cap.release()
    return float(np.mean(diffs))


def write_calibration(camera, path):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", camera.width)
    fs.write("image_height", camera.height)
    fs.write("camera_matrix", camera.K)
    fs.write("distortion_coefficients", np.asarray(camera.distortion, float).reshape(1, -1))
    fs.release()


def rates_rms(log_dir, flow_window=3):
    """Smoother estimates of a tracked log against its truth: RMS per rate and together, deg/s."""
    import vgraph

    result = vgraph.evaluate(log_dir, vgraph.estimate(log_dir, flow_window=flow_window))
    rms = {q: float(np.rad2deg(result[q]["rms"])) for q in RATES}
    rms["pqr"] = float(np.sqrt(np.mean([rms[q] ** 2 for q in RATES])))
    return rms


_MEMORY = """
import cv2, json, sys
cv2.setNumThreads(1)
from vgraph.datasets.video import import_video
from vgraph.tracker import track_log
import_video(sys.argv[1], sys.argv[2], sys.argv[3], force=True, frame_format=sys.argv[5])
track_log(sys.argv[3], **json.loads(sys.argv[4]))
peak = next(int(l.split()[1]) for l in open("/proc/self/status") if l.startswith("VmHWM:"))
print(json.dumps({"peak_rss_mb": peak / 1024}))
"""


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0, help="flight time rendered, s")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--dir", help="working directory (default: a temporary one, removed)")
    ap.add_argument("--max-features", type=int)
    ap.add_argument("--window", type=int)
    ap.add_argument("--levels", type=int)
    ap.add_argument("--refill-below", type=float)
    ap.add_argument("--fb-levels", type=int)
    ap.add_argument("--flow-window", type=int, choices=(3, 7), default=3,
                    help="frames per flow derivative in the estimates (default 3)")
    ap.add_argument("--codec", choices=sorted(CODECS), default="h264")
    ap.add_argument("--crf", type=int, default=DEFAULT_CRF,
                    help=f"h264 quality, x264's constant rate factor (default {DEFAULT_CRF})")
    ap.add_argument("--scenario", default="paper", help="shipped scenario (default paper)")
    ap.add_argument("--seed", type=int, help="the scenario's city seed (default its own)")
    ap.add_argument("--frame-format", choices=("pgm", "png"), default="pgm")
    args = ap.parse_args()
    options = {k: v for k, v in (("max_features", args.max_features),
                                 ("win_size_px", args.window), ("max_level", args.levels),
                                 ("refill_below", args.refill_below),
                                 ("fb_max_level", args.fb_levels))
               if v is not None}
    from vgraph.datasets.video import import_video
    from vgraph.tracker import track_log

    root = Path(args.dir) if args.dir else Path(tempfile.mkdtemp(prefix="bench_video_"))
    root.mkdir(parents=True, exist_ok=True)
    try:
        t0 = time.perf_counter()
        if (root / "png" / "frames.csv").exists():
            from vgraph.datasets.flightlog import read_camera

            png, camera, fps = root / "png", read_camera(root / "png" / "camera.yaml"), \
                float(load_flight(args.scenario, args.seed).fps)
        else:
            png, camera, fps = render_flight(root, args.seconds, args.scenario, args.seed)
        mp4 = root / f"flight{CODECS[args.codec]}"
        n = write_video(png, camera, fps, mp4, args.codec, crf=args.crf)
        write_calibration(camera, root / "calib.yaml")
        print(f"rendered {n} frames of {camera.width} x {camera.height} and encoded "
              f"{mp4.stat().st_size / 1e6:.1f} MB of {args.codec}"
              f"{f' (CRF {args.crf})' if args.codec == 'h264' else ''} in "
              f"{time.perf_counter() - t0:.0f} s; decoded frames differ from the rendered ones by "
              f"{codec_loss(png, mp4):.2f} grey levels on average", flush=True)

        log = root / "mp4log"
        stages = {"import": [], "track": []}
        for _ in range(args.repeats):
            for stage in stages:
                w, c = time.perf_counter(), time.process_time()
                if stage == "import":
                    import_video(mp4, root / "calib.yaml", log, force=True,
                                 frame_format=args.frame_format)
                else:
                    track_log(log, **options)
                stages[stage].append((time.perf_counter() - w, time.process_time() - c))
        print(f"tracker settings {options or 'default'}, {args.frame_format} frames; one core, "
              f"median of {args.repeats}:")
        total_w = total_c = 0.0
        for stage, runs in stages.items():
            wall, cpu = np.median([r[0] for r in runs]), np.median([r[1] for r in runs])
            total_w, total_c = total_w + wall, total_c + cpu
            print(f"  {stage:7s} {n / wall:6.1f} frames/s wall  {n / cpu:6.1f} frames/s CPU")
        print(f"  both    {n / total_w:6.1f} frames/s wall  {n / total_c:6.1f} frames/s CPU",
              flush=True)
        verdict = "PASS" if n / total_c >= TARGET_FRAMES_PER_S else "FAIL"
        print(f"target import + track >= {TARGET_FRAMES_PER_S:.0f} frames/s CPU: {verdict} "
              f"({n / total_c:.1f})", flush=True)

        peaks = []
        for frames in MEMORY_FRAMES:
            video = root / f"memory_{frames}{CODECS[args.codec]}"
            write_video(png, camera, fps, video, args.codec, frames, args.crf)
            out = subprocess.run([sys.executable, "-c", _MEMORY, str(video),
                                  str(root / "calib.yaml"), str(root / "memlog"),
                                  json.dumps(options), args.frame_format],
                                 capture_output=True, text=True, check=True)
            peaks.append(json.loads(out.stdout.strip().splitlines()[-1])["peak_rss_mb"])
            print(f"  peak RSS importing + tracking {frames:4d} frames: {peaks[-1]:.1f} MB",
                  flush=True)
        verdict = "PASS" if peaks[-1] <= MEMORY_GROWTH * peaks[0] else "FAIL"
        print(f"target memory flat in the video's length (peak at {MEMORY_FRAMES[-1]} frames "
              f"<= {MEMORY_GROWTH:.2f} x at {MEMORY_FRAMES[0]}): {verdict} "
              f"({peaks[-1] / peaks[0]:.3f} x)", flush=True)

        shutil.copyfile(png / "truth.csv", log / "truth.csv")
        mp4_rms = rates_rms(log, args.flow_window)
        ref = root / "pngtracked"
        shutil.rmtree(ref, ignore_errors=True)
        shutil.copytree(png, ref)
        (ref / "tracks.csv").unlink(missing_ok=True)
        track_log(ref, **options)
        png_rms = rates_rms(ref, args.flow_window)
        print("rates RMS, deg/s (smoother)   p       q       r       pqr")
        for name, r in ((f"{args.codec} import + track", mp4_rms),
                        ("PNG frames + track", png_rms)):
            print(f"  {name:26s} {r['p']:.4f}  {r['q']:.4f}  {r['r']:.4f}  {r['pqr']:.4f}")
        print("  ratio video / PNG          " + "  ".join(
            f"{mp4_rms[q] / png_rms[q]:.3f}" for q in (*RATES, "pqr")))
        ratio = mp4_rms["pqr"] / png_rms["pqr"]
        verdict = "PASS" if ratio <= TARGET_RMS_RATIO else "FAIL"
        print(f"target video rates RMS <= {TARGET_RMS_RATIO} x the PNG frames': {verdict} "
              f"({ratio:.2f} x)")
    finally:
        if not args.dir:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
