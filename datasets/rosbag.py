"""Import a ROS 1 or ROS 2 bag (camera images, optionally a gyro) as a vgraph log.

Bags are read with rosbags (pure Python: ROS 1 ``.bag`` files, ROS 2 bag folders, sqlite3 or
MCAP storage; the message definitions stored in the bag are used).

Images, from ``image_topic``
    ``sensor_msgs/Image`` in ``mono8``, ``rgb8``, ``bgr8``, ``rgba8``, ``bgra8`` (or ``8UC1``,
    ``8UC3``, taken as mono and BGR), honouring ``step`` (row padding); or
    ``sensor_msgs/CompressedImage`` (anything ``cv2.imdecode`` reads: JPEG, PNG, ...). Each
    frame is stored as an 8-bit grey PNG in ``frames/`` (lossless; grey is what the tracker
    reads), one message at a time.
Times
    ``header.stamp`` (the sensor's clock), or, when the first image's stamp is zero (a driver
    that leaves it unset), the bag's receive times for images and gyro alike. ``t_s`` counts
    seconds from the first image.
Calibration
    A file (``calib``: :func:`vgraph.datasets.calibration.read_calibration`: OpenCV, Kalibr or
    vgraph's), else the bag's ``sensor_msgs/CameraInfo`` (``K``, ``D``, ``distortion_model``
    ``plumb_bob`` or ``rational_polynomial``, ``width``, ``height``; first message): from the
    image topic's sibling ``.../camera_info``, else the bag's only CameraInfo topic.
Rate truth, from ``imu_topic``
    ``sensor_msgs/Imu`` ``angular_velocity`` (rad/s, the IMU's axes) at ``header.stamp``,
    rotated into body axes: ``omega_body = R_body_camera @ R_cam_imu @ omega_imu`` when the
    calibration is a Kalibr camchain with ``T_cam_imu`` (the IMU being the one calibrated
    with this camera; without a ``mount`` option the camera's mount is Kalibr's own,
    ``R_body_camera = R_cam_imu^T``, so the IMU's axes are the body's). Otherwise by
    ``imu_axes``: ``"frd"`` (the default: the IMU's axes are the body's, x nose, y right wing,
    z down), ``"flu"`` (ROS REP 103's body axes, x forward, y left, z up: y and z change sign),
    or ``R_body_imu`` itself; the result says which.

Nothing is half-written: the log is assembled beside ``out_dir`` and moved in once complete.
"""
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from vgraph.datasets.calibration import Calibration, from_opencv_mapping, read_calibration
from vgraph.datasets.flightlog import (CAMERA_FILE, FRAMES_DIR, FRAMES_FILE, TRUTH_FILE,
                                       LogFormatError, check_log_directory, frame_file,
                                       staged_log, write_camera, write_frames, write_truth)
# the frames are grey PNGs at the compression level of import-video's --frame-format png
from vgraph.datasets.video import PNG_COMPRESSION, camera_with_mount, rotation_from_entries

IMAGE_TYPE = "sensor_msgs/msg/Image"
COMPRESSED_TYPE = "sensor_msgs/msg/CompressedImage"
IMU_TYPE = "sensor_msgs/msg/Imu"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"
#: ``sensor_msgs/Image`` encodings read: channels and the conversion to grey.
ENCODINGS = {"mono8": (1, None), "8UC1": (1, None), "rgb8": (3, cv2.COLOR_RGB2GRAY),
             "bgr8": (3, cv2.COLOR_BGR2GRAY), "8UC3": (3, cv2.COLOR_BGR2GRAY),
             "rgba8": (4, cv2.COLOR_RGBA2GRAY), "bgra8": (4, cv2.COLOR_BGRA2GRAY)}
_ROS1_MAGIC = b"#ROSBAG V2.0\n"


@dataclass
class BagImport:
    """What :func:`import_bag` wrote.

    Attributes
    ----------
    camera : CameraModel
    frames : table
        ``frame``, ``t_s`` (s), ``file``.
    truth : table or None
        ``t_s``, ``p_rad_s, q_rad_s, r_rad_s`` (body axes, rad/s), with an IMU topic.
    ros_version : int
        1 or 2.
    image_type : str
        ``sensor_msgs/msg/Image`` or ``sensor_msgs/msg/CompressedImage``.
    calibration : str
        Where the camera came from: the file's format (``opencv``, ``kalibr``, ``vgraph``) or
        ``camera_info TOPIC``.
    mount : str
        ``"option"``, ``"calibration"`` or ``"default"`` (the nose).
    imu_axes : str or None
        ``"kalibr T_cam_imu"`` (rotated into body axes), ``"taken as body"``, ``"frd"``,
        ``"flu"`` or ``"option"`` (an ``R_body_imu`` given).
    time_source : str
        ``"header"`` (``header.stamp``) or ``"bag"`` (receive times).
    n_imu_dropped : int
        Gyro samples left out: not finite, or repeating a time.
    """

    camera: object
    frames: dict
    truth: dict | None
    ros_version: int
    image_type: str
    calibration: str
    mount: str
    imu_axes: str | None
    time_source: str
    n_imu_dropped: int = 0


def _err(where, problem):
    return LogFormatError(f"{where}: {problem}")


def _msgtype(name):
    """``pkg/msg/Type`` for ``pkg/Type`` (ROS 1's spelling) too."""
    parts = name.split("/")
    return f"{parts[0]}/msg/{parts[-1]}" if len(parts) == 2 else name


def open_bag(path):
    """An unopened :class:`rosbags.highlevel.AnyReader` on a ROS 1 or ROS 2 bag.

    Raises
    ------
    LogFormatError
        Missing path; a ROS 1 bag whose name does not end in ``.bag`` (rosbags tells the
        versions apart by that).
    """
    from rosbags.highlevel import AnyReader, AnyReaderError

    path = Path(path)
    if not path.exists():
        raise _err(path, "no such ROS bag (a ROS 1 .bag file or a ROS 2 bag folder)")
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise _err(path, "not a ROS 2 bag folder (no metadata.yaml); a ROS 1 bag is a .bag "
                         "file")
    if path.is_file():
        with open(path, "rb") as f:
            ros1 = f.read(len(_ROS1_MAGIC)) == _ROS1_MAGIC
        if ros1 and path.suffix != ".bag":
            raise _err(path, "is a ROS 1 bag but not named *.bag: rename it (rosbags tells "
                             "ROS 1 from ROS 2 bags by the name)")
    try:
        return AnyReader([path])
    except (AnyReaderError, OSError, ValueError, KeyError) as exc:
        raise _err(path, f"not a readable ROS bag: {exc}") from None


def _stamp_ns(msg):
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _connections(path, reader, topic, types, role):
    conns = [c for c in reader.connections if c.topic == topic]
    if not conns:
        known = sorted({c.topic for c in reader.connections
                        if _msgtype(c.msgtype) in types})
        raise _err(path, f"no topic {topic!r} ({role}); the bag's "
                         f"{' / '.join(t.split('/')[-1] for t in types)} topics: "
                         f"{', '.join(known) or 'none'}")
    kinds = {_msgtype(c.msgtype) for c in conns}
    if not kinds <= set(types) or len(kinds) != 1:
        raise _err(path, f"topic {topic} holds {', '.join(sorted(kinds))}, not "
                         f"{' or '.join(types)} ({role})")
    return conns, kinds.pop()


def _info_calibration(path, reader, image_topic):
    """The camera of the bag's CameraInfo for ``image_topic``, as a :class:`Calibration`."""
    infos = sorted({c.topic for c in reader.connections if _msgtype(c.msgtype) == INFO_TYPE})
    parts = image_topic.rstrip("/").split("/")
    siblings = ["/".join(parts[:i]) + "/camera_info" for i in range(len(parts) - 1, 0, -1)]
    topic = next((s for s in siblings if s in infos), infos[0] if len(infos) == 1 else None)
    if topic is None:
        raise _err(path, f"no calibration for {image_topic}: give --calib FILE (the bag's "
                         f"CameraInfo topics: {', '.join(infos) or 'none'})")
    conns = [c for c in reader.connections if c.topic == topic]
    where = f"{path} ({topic})"
    for conn, _, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        K = getattr(msg, "k", getattr(msg, "K", None))
        D = getattr(msg, "d", getattr(msg, "D", None))
        D = np.asarray(D, dtype=float)
        model = str(msg.distortion_model).strip() or ("plumb_bob" if not np.any(D) else "")
        data = {"image_width": int(msg.width), "image_height": int(msg.height),
                "camera_matrix": {"rows": 3, "cols": 3,
                                  "data": np.asarray(K, dtype=float).tolist()},
                "distortion_coefficients": {"rows": 1, "cols": int(D.size),
                                            "data": D.tolist()},
                "distortion_model": model or "unnamed"}
        # the same checks as a ROS camera_info YAML file (calibration.py's OpenCV reader)
        return Calibration(from_opencv_mapping(where, data), "camera_info", False, where), topic
    raise _err(where, "holds no CameraInfo message")


def _grey(where, msg, kind):
    """A message's image as 8-bit grey, shape (H, W)."""
    if kind == COMPRESSED_TYPE:
        # decoded as stored, then made grey as the raw images are (libpng's and libjpeg's own
        # grey conversions round differently)
        img = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_UNCHANGED)
        if img is None:
            raise _err(where, f"cannot decode the compressed image (format {msg.format!r})")
        if img.dtype != np.uint8:
            raise _err(where, f"compressed image of {img.dtype} pixels (format "
                              f"{msg.format!r}); only 8-bit images are supported")
        if img.ndim == 3:
            code = {3: cv2.COLOR_BGR2GRAY, 4: cv2.COLOR_BGRA2GRAY}.get(img.shape[2])
            img = cv2.cvtColor(img, code) if code is not None else img[:, :, 0]
        return img
    enc = str(msg.encoding)
    if enc not in ENCODINGS:
        raise _err(where, f"image encoding {enc!r} is not supported (only "
                          f"{', '.join(ENCODINGS)})")
    ch, code = ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    data = np.asarray(msg.data, dtype=np.uint8)
    if h < 1 or w < 1 or step < w * ch or data.size < h * step:
        raise _err(where, f"{w} x {h} {enc} image with step {step} holds {data.size} bytes")
    img = data[:h * step].reshape(h, step)[:, :w * ch]
    if ch == 1:
        return np.ascontiguousarray(img)
    return cv2.cvtColor(np.ascontiguousarray(img.reshape(h, w, ch)), code)


#: ``R_body_imu`` of the IMU axis conventions ``imu_axes`` names: FRD (the body's own) and
#: ROS REP 103's FLU (x forward, y left, z up).
IMU_AXES = {"frd": np.eye(3), "flu": np.diag([1.0, -1.0, -1.0])}


def _imu_rotation(cal, cam, has_calib, imu_axes=None):
    """``R_body_imu`` (3, 3) and how it was found."""
    kalibr = has_calib and cal.format == "kalibr" and cal.has_mount
    if kalibr and imu_axes is not None:
        raise ValueError("the Kalibr camchain's T_cam_imu already relates the IMU to the camera: "
                         "drop the IMU axes option (give the camera's mount instead)")
    if kalibr:
        # Kalibr's camera mount is R_cam_imu^T, so R_cam_imu is its transpose
        return cam.R_body_camera @ cal.camera.R_body_camera.T, "kalibr T_cam_imu"
    if imu_axes is None:
        return np.eye(3), "taken as body"
    if isinstance(imu_axes, str) and "," not in imu_axes:
        if imu_axes.lower() not in IMU_AXES:
            raise ValueError(f"IMU axes must be {' or '.join(IMU_AXES)} or R_body_imu as 9 "
                             f"numbers, row by row, got {imu_axes!r}")
        return IMU_AXES[imu_axes.lower()].copy(), imu_axes.lower()
    R = rotation_from_entries(imu_axes, f"IMU axes must be {' or '.join(IMU_AXES)} or "
                              "R_body_imu as 9 numbers, row by row, forming a rotation")
    return R, "option"


def import_bag(path, image_topic, out_dir, imu_topic=None, calib=None, mount=None,
               camera="cam0", force=False, progress=False, imu_axes=None):
    """Turn a ROS bag's camera images (and gyro) into a log directory (without tracks).

    Parameters
    ----------
    path : path
        ROS 1 ``.bag`` file or ROS 2 bag folder.
    image_topic : str
        ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage`` topic.
    out_dir : path
        Log directory to write: new, empty, or (with ``force``) an old log.
    imu_topic : str, optional
        ``sensor_msgs/Imu`` topic: its gyro becomes ``truth.csv``.
    calib : path, optional
        Calibration file; default the bag's CameraInfo.
    mount : str or array (3, 3), optional
        As :func:`vgraph.datasets.video.import_video`.
    camera : str
        Camera of a Kalibr camchain.
    force : bool
        Replace an old log in ``out_dir`` (once the import has succeeded).
    progress : bool
        Progress bar on stderr.
    imu_axes : {"frd", "flu"}, array (3, 3) or str, optional
        The IMU's axes where no Kalibr ``T_cam_imu`` gives them (module docstring): a name, or
        ``R_body_imu`` (an array, or nine entries row by row); default FRD.

    Returns
    -------
    BagImport

    Raises
    ------
    LogFormatError
        Unreadable bag; missing topic or one of another type; no calibration; an image of
        another size than the calibration's, undecodable or in an unsupported encoding; image
        times not increasing; an IMU topic without messages.
    ValueError
        A bad mount; ``out_dir`` holding files that are not a log's.
    OSError
        ``out_dir`` not empty (without ``force``) or not writable.
    """
    from rosbags.highlevel import AnyReaderError
    from rosbags.serde import SerdeError

    check_log_directory(out_dir, force=force)            # before any work
    cal = read_calibration(calib, camera=camera) if calib is not None else None
    reader = open_bag(path)
    path = Path(path)
    try:
        with reader:
            img_conns, kind = _connections(path, reader, image_topic,
                                           (IMAGE_TYPE, COMPRESSED_TYPE), "images")
            imu_conns = _connections(path, reader, imu_topic, (IMU_TYPE,), "gyro")[0] \
                if imu_topic is not None else None
            if cal is None:
                cal, info_topic = _info_calibration(path, reader, image_topic)
                source = f"camera_info {info_topic}"
            else:
                source = cal.format
            cam, mount_source = camera_with_mount(cal, mount)
            R_body_imu, imu_axes = _imu_rotation(cal, cam, calib is not None, imu_axes)
            with staged_log(out_dir) as log:
                frames, by_bag = _write_frames(path, reader, img_conns, kind, image_topic, cam,
                                               log, calib if calib is not None else source,
                                               progress)
                t0 = frames.pop("t_ns0")
                truth, n_dropped = (None, 0)
                if imu_conns is not None:
                    truth, n_dropped = _gyro_truth(path, reader, imu_conns, imu_topic,
                                                   R_body_imu, t0, by_bag)
                    write_truth(log / TRUTH_FILE, truth)
                write_camera(log / CAMERA_FILE, cam)
                write_frames(log / FRAMES_FILE, frames)
    except (AnyReaderError, SerdeError) as exc:
        raise _err(path, f"cannot read the bag: {exc}") from None
    return BagImport(camera=cam, frames=frames, truth=truth,
                     ros_version=2 if reader.is2 else 1, image_type=kind, calibration=source,
                     mount=mount_source, imu_axes=imu_axes if imu_topic is not None else None,
                     time_source="bag" if by_bag else "header", n_imu_dropped=n_dropped)


def _write_frames(path, reader, conns, kind, topic, cam, log, calib_name, progress):
    """Decode and write every image; returns the frames table (plus ``t_ns0``), by-bag flag."""
    (log / FRAMES_DIR).mkdir()
    stream = reader.messages(connections=conns)
    if progress:
        from tqdm import tqdm
        stream = tqdm(stream, total=sum(c.msgcount for c in conns), desc="import",
                      unit="frame")
    times, files, by_bag = [], [], None
    for k, (conn, bag_ns, raw) in enumerate(stream):
        where = f"{path} ({topic}, message {k + 1})"
        msg = reader.deserialize(raw, conn.msgtype)
        stamp = _stamp_ns(msg)
        if by_bag is None:
            by_bag = stamp == 0
        t = int(bag_ns) if by_bag else stamp
        if times and t <= times[-1]:
            raise _err(where, f"image time {t} ns is not after the previous image's "
                              f"{times[-1]} ns ({'bag' if by_bag else 'header'} times)")
        img = _grey(where, msg, kind)
        if img.shape != (cam.height, cam.width):
            raise _err(calib_name, f"calibration is for {cam.width} x {cam.height} images but "
                                   f"{topic} message {k + 1} is {img.shape[1]} x {img.shape[0]}")
        rel = frame_file(k)
        if not cv2.imwrite(str(log / rel), img, [cv2.IMWRITE_PNG_COMPRESSION, PNG_COMPRESSION]):
            raise OSError(f"{log / rel}: could not write image")
        times.append(t)
        files.append(rel)
    if not files:
        raise _err(path, f"topic {topic} holds no images")
    t_ns = np.array(times, dtype=np.int64)
    return {"frame": np.arange(len(files)), "t_s": (t_ns - t_ns[0]) * 1e-9,
            "file": np.array(files, dtype=object), "t_ns0": int(t_ns[0])}, bool(by_bag)


def _gyro_truth(path, reader, conns, topic, R_body_imu, t0_ns, by_bag):
    """``truth.csv``'s table from the IMU messages, and the samples left out."""
    t, w = [], []
    for conn, bag_ns, raw in reader.messages(connections=conns):
        msg = reader.deserialize(raw, conn.msgtype)
        t.append(int(bag_ns) if by_bag else _stamp_ns(msg))
        v = msg.angular_velocity
        w.append((float(v.x), float(v.y), float(v.z)))
    if not t:
        raise _err(path, f"topic {topic} holds no Imu messages")
    t = np.array(t, dtype=np.int64)
    w = np.array(w, dtype=float) @ R_body_imu.T
    order = np.argsort(t, kind="stable")
    t, w = t[order], w[order]
    keep = np.all(np.isfinite(w), axis=1) & np.concatenate([[True], np.diff(t) > 0])
    if not keep.any():
        raise _err(path, f"topic {topic}: no finite angular_velocity")
    t, w = t[keep], w[keep]
    return {"t_s": (t - t0_ns) * 1e-9, "p_rad_s": w[:, 0], "q_rad_s": w[:, 1],
            "r_rad_s": w[:, 2]}, int((~keep).sum())
