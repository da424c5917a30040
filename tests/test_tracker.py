"""KLT tracker on synthetic warps with known motion; track bookkeeping; track_log files."""
import cv2
import numpy as np
import pytest

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.flightlog import read_tracks, write_camera, write_frames, write_tracks
from vgraph.tracker import EXACT_TRACKS_FILE, FeatureTracker, track_frames, track_log

W, H = 320, 240


def _texture(rng, width=W, height=H):
    """Blocky random texture with many corners, slightly blurred (band-limited)."""
    coarse = rng.uniform(0, 255, (height // 6 + 1, width // 6 + 1)).astype(np.float32)
    img = cv2.resize(coarse, None, fx=6, fy=6, interpolation=cv2.INTER_NEAREST)[:height, :width]
    fine = cv2.resize(rng.uniform(-40, 40, (height // 2, width // 2)).astype(np.float32),
                      (width, height), interpolation=cv2.INTER_NEAREST)
    return np.clip(cv2.GaussianBlur(img + fine, (0, 0), 1.2), 0, 255).astype(np.uint8)


def _warp(img, A):
    return cv2.warpAffine(img, A, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC,
                          borderMode=cv2.BORDER_REFLECT)


def _pairs(tracks, a=0, b=1):
    """Positions in frames a and b of the tracks seen in both."""
    fa, fb = tracks["frame"] == a, tracks["frame"] == b
    common, ia, ib = np.intersect1d(tracks["track_id"][fa], tracks["track_id"][fb],
                                    return_indices=True)
    xy = np.column_stack([tracks["x_px"], tracks["y_px"]])
    return common, xy[fa][ia], xy[fb][ib]


def _errors(p0, p1, A, margin=25):
    """Tracking error against the affine map, for features away from the reflected border."""
    pred = p0 @ A[:, :2].T + A[:, 2]
    ok = ((pred[:, 0] > margin) & (pred[:, 0] < W - margin) & (pred[:, 1] > margin)
          & (pred[:, 1] < H - margin))
    return np.linalg.norm(p1 - pred, axis=1)[ok]


def test_known_shift_is_recovered_to_subpixel_accuracy():
    img = _texture(np.random.default_rng(0))
    A = np.array([[1.0, 0.0, 7.3], [0.0, 1.0, -4.6]])
    tracks = track_frames([img, _warp(img, A)], [0.0, 1 / 30], max_features=200)
    _, p0, p1 = _pairs(tracks)
    err = _errors(p0, p1, A)
    assert len(err) > 100
    assert np.median(err) < 0.06 and np.max(err) < 0.15


def test_roll_of_100_deg_per_s_at_30_fps_is_followed():
    """3.33 degrees per frame about the image centre: up to ~7 px at these image corners."""
    img = _texture(np.random.default_rng(1))
    A = cv2.getRotationMatrix2D(((W - 1) / 2, (H - 1) / 2), 100.0 / 30.0, 1.0)
    frames = [img]
    for _ in range(4):
        frames.append(_warp(frames[-1], A))
    tracks = track_frames(frames, np.arange(5) / 30.0, max_features=200)
    for k in range(4):
        _, p0, p1 = _pairs(tracks, k, k + 1)
        err = _errors(p0, p1, A)
        assert len(err) > 100
        # Translation-only LK on a rotated patch: errors of a tenth of a pixel or so.
        assert np.median(err) < 0.2 and np.max(err) < 0.5


def test_fast_roll_at_full_resolution_is_followed():
    """640 x 480, 100 deg/s at 30 fps: corners move ~23 px per frame."""
    rng = np.random.default_rng(2)
    img = _texture(rng, 640, 480)
    A = cv2.getRotationMatrix2D((319.5, 239.5), -100.0 / 30.0, 1.0)
    b = _warp(img, A)
    tracks = track_frames([img, b], [0.0, 1 / 30], max_features=300)
    _, p0, p1 = _pairs(tracks)
    pred = p0 @ A[:, :2].T + A[:, 2]
    moved = np.linalg.norm(pred - p0, axis=1)
    err = np.linalg.norm(p1 - pred, axis=1)
    assert np.max(moved) > 15.0
    assert len(err) > 0.8 * 300 * 0.8
    assert np.median(err) < 0.2 and np.max(err) < 0.5


@pytest.mark.parametrize("fb_max_level", [None, 1, 0])
def test_forward_backward_check_drops_an_occluded_feature(fb_max_level):
    """Also with a backward pass on fewer pyramid levels than the forward one."""
    rng = np.random.default_rng(3)
    img = _texture(rng)
    tracker = FeatureTracker(max_features=150, fb_max_level=fb_max_level)
    ids0, xy0 = tracker.step(img)
    A = np.array([[1.0, 0.0, 3.0], [0.0, 1.0, 2.0]])
    nxt = _warp(img, A)
    # Pick features well inside; cover one with a flat patch and one with unrelated texture.
    centre = np.linalg.norm(xy0 - [W / 2, H / 2], axis=1)
    order = np.argsort(centre)
    victims = ids0[order[:1]].tolist()
    far = [k for k in order if 60 < centre[k] < 90][0]
    victims.append(ids0[far])
    other = _texture(np.random.default_rng(99))
    for n, vid in enumerate(victims):
        x, y = np.round(xy0[ids0 == vid][0] + A[:, 2]).astype(int)
        r = 14
        if n == 0:
            nxt[y - r:y + r, x - r:x + r] = 128
        else:
            nxt[y - r:y + r, x - r:x + r] = other[y - r:y + r, x - r:x + r]
    ids1, _ = tracker.step(nxt)
    for vid in victims:
        assert vid not in ids1
    survivors = np.intersect1d(ids0, ids1)
    assert len(survivors) > 0.8 * len(ids0)


def test_ids_never_reused_and_new_corners_fill_the_entering_side():
    img = _texture(np.random.default_rng(4), W + 400, H)
    frames = [img[:, 20 * k:20 * k + W] for k in range(12)]     # scene moves left 20 px/frame
    tracks = track_frames(frames, np.arange(12) / 30.0, max_features=120, min_length=1)
    seen_last = {}
    for k in range(12):
        ids = tracks["track_id"][tracks["frame"] == k]
        assert len(np.unique(ids)) == len(ids)
        for i in ids:
            # An id, once gone, never comes back.
            assert seen_last.get(i, k - 1) == k - 1
            seen_last[i] = k
        assert len(ids) >= 0.8 * 120
    first_seen = {}
    for f, i, x in zip(tracks["frame"], tracks["track_id"], tracks["x_px"]):
        first_seen.setdefault(i, (f, x))
    # Ids count up with the frame of birth; late-born tracks start on the entering (right) side.
    births = sorted(first_seen.items())
    assert all(births[j][1][0] <= births[j + 1][1][0] for j in range(len(births) - 1))
    late = [x for f, x in first_seen.values() if f >= 1]
    assert len(late) > 50
    assert np.median(late) > W - 80
    # Tracks leaving on the left are gone and their motion was right.
    _, p0, p1 = _pairs(tracks, 5, 6)
    np.testing.assert_allclose(p1 - p0, [[-20.0, 0.0]] * len(p0), atol=0.3)


def test_refill_waits_until_the_tracks_fall_below_the_fraction():
    """refill_below=0.8: corners are added only in frames where the surviving tracks number
    fewer than 0.8 times the count after the last top-up, and then up to max_features."""
    img = _texture(np.random.default_rng(4), W + 600, H)
    tracker = FeatureTracker(max_features=120, refill_below=0.8)
    topped_up, n_after, skipped = 0, None, 0
    prev_ids = None
    for k in range(25):                     # the scene moves left 20 px a frame
        ids, _ = tracker.step(img[:, 20 * k:20 * k + W])
        if prev_ids is None:
            n_after = len(ids)
            assert n_after >= 0.9 * 120
        else:
            survivors = len(np.intersect1d(ids, prev_ids))
            born = len(ids) - survivors
            if born:
                assert survivors < 0.8 * n_after
                topped_up += 1
                n_after = len(ids)
                assert n_after >= 0.9 * 120
            else:
                assert survivors >= 0.8 * n_after
                skipped += 1
        prev_ids = ids
    assert topped_up >= 3 and skipped >= 6


def test_bad_input_is_rejected():
    img = _texture(np.random.default_rng(5))
    with pytest.raises(ValueError, match="times"):
        track_frames([img, img], [0.0])
    with pytest.raises(ValueError, match="increasing"):
        track_frames([img, img], [0.0, 0.0])
    with pytest.raises(ValueError, match="max_features"):
        track_frames([img], [0.0], max_features=0)
    with pytest.raises(ValueError, match="refill_below"):
        track_frames([img], [0.0], refill_below=0.0)
    with pytest.raises(ValueError, match="fb_max_level"):
        track_frames([img], [0.0], fb_max_level=-1)
    with pytest.raises(ValueError, match="size changed"):
        track_frames([img, img[:100]], [0.0, 1.0])
    with pytest.raises(ValueError, match="cannot read"):
        track_frames(["/nonexistent.png"], [0.0])


def _log(tmp_path, rng):
    img = _texture(rng)
    A = np.array([[1.0, 0.0, 2.0], [0.0, 1.0, 1.0]])
    files = []
    (tmp_path / "frames").mkdir()
    for k in range(3):
        files.append(f"frames/{k:06d}.png")
        cv2.imwrite(str(tmp_path / files[-1]), img)
        img = _warp(img, A)
    write_frames(tmp_path / "frames.csv", {"frame": np.arange(3), "t_s": np.arange(3) / 30.0,
                                           "file": files})
    write_camera(tmp_path / "camera.yaml", CameraModel.from_fov(W, H))


def _exact(n_frames, value):
    return {"frame": np.arange(n_frames), "t_s": np.arange(n_frames) / 30.0,
            "track_id": np.zeros(n_frames, int), "x_px": np.full(n_frames, value),
            "y_px": np.full(n_frames, value)}


def test_track_log_keeps_the_exact_tracks_aside(tmp_path):
    _log(tmp_path, np.random.default_rng(6))
    write_tracks(tmp_path / "tracks.csv", _exact(3, 5.0))
    exact_text = (tmp_path / "tracks.csv").read_text()
    tracks = track_log(tmp_path, max_features=50)
    assert (tmp_path / EXACT_TRACKS_FILE).read_text() == exact_text
    back = read_tracks(tmp_path / "tracks.csv")
    assert len(back["frame"]) == len(tracks["frame"]) > 60
    np.testing.assert_array_equal(back["track_id"], tracks["track_id"])
    # Running again replaces the tracker's own tracks and leaves the exact ones alone.
    track_log(tmp_path, max_features=40)
    assert (tmp_path / EXACT_TRACKS_FILE).read_text() == exact_text
    assert len(read_tracks(tmp_path / "tracks.csv")["frame"]) < len(back["frame"])
    # New exact tracks while old exact ones are kept aside: refuse rather than lose either.
    write_tracks(tmp_path / "tracks.csv", _exact(3, 7.0))
    with pytest.raises(FileExistsError, match="move one of them away"):
        track_log(tmp_path, max_features=40)
    assert (tmp_path / EXACT_TRACKS_FILE).read_text() == exact_text


def test_track_log_reports_a_missing_frame(tmp_path):
    _log(tmp_path, np.random.default_rng(7))
    (tmp_path / "frames" / "000001.png").unlink()
    with pytest.raises(ValueError, match="000001.png.*missing"):
        track_log(tmp_path)


def test_track_log_leaves_tracks_alone_when_tracking_fails(tmp_path):
    _log(tmp_path, np.random.default_rng(8))
    write_tracks(tmp_path / "tracks.csv", _exact(3, 5.0))
    exact_text = (tmp_path / "tracks.csv").read_text()
    (tmp_path / "frames" / "000002.png").write_bytes(b"not a png")
    with pytest.raises(ValueError, match="000002.png"):
        track_log(tmp_path, max_features=50)
    assert (tmp_path / "tracks.csv").read_text() == exact_text
    assert not (tmp_path / EXACT_TRACKS_FILE).exists()
    assert not (tmp_path / "tracks_tracker.txt").exists()
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_frames_are_streamed_one_at_a_time():
    """A generator of frames is consumed lazily, and old frames are not kept."""
    import gc
    import weakref

    rng = np.random.default_rng(9)
    base = _texture(rng)
    A = np.array([[1.0, 0.0, 1.5], [0.0, 1.0, -0.5]])
    alive = []

    def frames(n, check=True):
        img = base
        for k in range(n):
            gc.collect()
            # Before frame k is made, at most the previous frame is still referenced.
            assert not check or sum(r() is not None for r in alive) <= 1
            img = _warp(img, A)
            alive.append(weakref.ref(img))
            yield img
    streamed = track_frames(frames(8), np.arange(8) / 30.0, max_features=80)
    assert len(alive) == 8
    listed = track_frames(list(frames(8, check=False)), np.arange(8) / 30.0, max_features=80)
    for c in listed:
        np.testing.assert_array_equal(streamed[c], listed[c])
    with pytest.raises(ValueError, match="more frames than the 3 times"):
        track_frames(frames(5), np.arange(3) / 30.0)
    with pytest.raises(ValueError, match="5 frames but 6 times"):
        track_frames(frames(5), np.arange(6) / 30.0)


def test_track_cli_options_reach_the_tracker(tmp_path, capsys):
    from vgraph.cli import main

    _log(tmp_path, np.random.default_rng(10))
    assert main(["track", str(tmp_path), "--max-features", "60", "--window", "15",
                 "--levels", "2", "--fb-threshold", "0.3", "--min-ncc", "0.8",
                 "--min-distance", "8", "--refill-below", "0.7", "--fb-levels", "2",
                 "--quiet"]) == 0
    record = dict(line.split(" ", 1) for line in
                  (tmp_path / "tracks_tracker.txt").read_text().splitlines()[1:])
    assert (record["max_features"], record["win_size_px"], record["max_level"],
            record["fb_threshold_px"], record["min_ncc"], record["min_distance_px"],
            record["refill_below"], record["fb_max_level"]) == \
        ("60", "15", "2", "0.3", "0.8", "8.0", "0.7", "2")
    capsys.readouterr()
    assert main(["track", str(tmp_path), "--min-ncc", "2", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "min_ncc must be in [-1, 1]" in err[0]
