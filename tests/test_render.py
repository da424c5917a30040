"""Ray-cast rendering: geometry against CameraModel.project, occlusion, texture, frames.csv."""
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.flightlog import read_frames, write_frames
from vgraph.datasets.render import CityRenderer, render_frame, render_frames
from vgraph.datasets.shading import cell_noise, pulse_train
from vgraph.factors.frames import rotation_ned_from_body


@dataclass
class _City:
    """Stand-in with the contract's field of vgraph.datasets.city.City."""
    boxes: np.ndarray


def _camera(distortion=None, width=160, height=120):
    kw = {} if distortion is None else {"distortion": np.asarray(distortion, dtype=float)}
    return CameraModel.from_fov(width, height, np.deg2rad(60.0), **kw)


def _to_camera(camera, p_ned, position, R_ned_body):
    """World points (N, 3) NED to OpenCV camera axes."""
    R_ned_cam = R_ned_body @ camera.R_body_camera
    return (np.asarray(p_ned, float) - position) @ R_ned_cam


@pytest.mark.parametrize("attitude", [(0.0, 0.0, 0.0), (0.4, 0.1, -0.3)])
def test_silhouette_matches_projected_corners(attitude):
    """The box's pixels are exactly the convex hull of its projected corners (within 1 px)."""
    camera = _camera()
    box = np.array([[80.0, -15.0, 110.0, 10.0, 40.0]])
    position = np.array([0.0, 0.0, -25.0])
    R = rotation_ned_from_body(*attitude)
    kind, depth = CityRenderer(camera, _City(box)).cast(position, R)
    n0, e0, n1, e1, h = box[0]
    corners = np.array([[n, e, d] for n in (n0, n1) for e in (e0, e1) for d in (-h, 0.0)])
    px = camera.project(_to_camera(camera, corners, position, R))
    hull = cv2.convexHull(px.astype(np.float32))
    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    dist = np.array([cv2.pointPolygonTest(hull, (float(x), float(y)), True)
                     for x, y in zip(xs.ravel(), ys.ravel())]).reshape(kind.shape)
    mask = kind == 0
    assert 0.05 < mask.mean() < 0.9            # the box is in view and not all there is
    assert np.all(mask[dist > 1.0])            # deep inside the hull: box
    assert not np.any(mask[dist < -1.0])       # clearly outside: not box
    # The depth puts every box pixel's hit on the box's surface.
    ys, xs = np.nonzero(mask)
    xn, yn = camera.normalise(np.column_stack([xs, ys]))
    p = (np.column_stack([xn, yn, np.ones_like(xn)]) * depth[ys, xs][:, None]
         @ (R @ camera.R_body_camera).T + position)
    lo, hi = np.array([n0, e0, -h]), np.array([n1, e1, 0.0])
    assert np.all((p > lo - 1e-3) & (p < hi + 1e-3))
    assert np.all(np.min(np.minimum(np.abs(p - lo), np.abs(p - hi)), axis=1) < 1e-3)


def test_nearer_box_hides_farther_box_whatever_their_order():
    camera = _camera()
    near = [60.0, -5.0, 70.0, 5.0, 50.0]
    far = [150.0, -40.0, 170.0, 40.0, 80.0]
    position = np.array([0.0, 0.0, -20.0])
    for boxes, i_near, i_far in (([near, far], 0, 1), ([far, near], 1, 0)):
        kind, depth = CityRenderer(camera, _City(np.array(boxes))).cast(position, np.eye(3))
        centre = kind[camera.height // 2, camera.width // 2]
        assert centre == i_near
        np.testing.assert_allclose(depth[camera.height // 2, camera.width // 2], 60.0,
                                   rtol=1e-5)
        assert np.any(kind == i_far)           # the far one shows around the near one
        np.testing.assert_allclose(depth[kind == i_near].min(), 60.0, rtol=1e-4)
        assert depth[kind == i_far].min() >= 150.0 * (1 - 1e-5)


def test_ground_pixels_reproject_through_the_distorted_camera():
    """Each pixel's ray hits the world point that CameraModel.project maps to that pixel."""
    camera = _camera(distortion=[-0.25, 0.06, 0.001, -0.0005, 0.0])
    position = np.array([5.0, -3.0, -40.0])
    R = rotation_ned_from_body(0.2, -0.5, 0.4)       # nose down: mostly ground in view
    renderer = CityRenderer(camera, None)
    kind, depth = renderer.cast(position, R)
    ys, xs = np.nonzero(kind == -2)
    assert len(xs) > 0.5 * kind.size
    xn, yn = camera.normalise(np.column_stack([xs, ys]))
    p_cam = np.column_stack([xn, yn, np.ones_like(xn)]) * depth[ys, xs][:, None]
    p_ned = p_cam @ (R @ camera.R_body_camera).T + position
    np.testing.assert_allclose(p_ned[:, 2], 0.0, atol=1e-3 * np.abs(position[2]))
    px = camera.project(_to_camera(camera, p_ned, position, R))
    err = np.hypot(px[:, 0] - xs, px[:, 1] - ys)
    assert np.max(err) < 0.05


def test_distorted_silhouette_follows_project():
    """A wall seen head-on: 1.5 px inside its projected edges is wall, 1.5 px outside is not."""
    camera = _camera(distortion=[-0.35, 0.1, 0.0, 0.0, 0.0])
    n0, e0, e1, h = 60.0, -30.0, 30.0, 30.0
    city = _City(np.array([[n0, e0, n0 + 20.0, e1, h]]))
    position = np.array([0.0, 0.0, -12.0])       # below the roof, within the wall's width
    kind, _ = CityRenderer(camera, city).cast(position, np.eye(3))
    # Points along the wall's edges (south face, north = n0), and the edges' inward normals.
    s = np.linspace(0.05, 0.95, 25)
    edges = [(np.column_stack([np.full_like(s, n0), e0 + s * (e1 - e0), np.full_like(s, -h)]),
              np.array([0.0, 0.0, 1.0])),                      # roof edge, inward is down
             (np.column_stack([np.full_like(s, n0), np.full_like(s, e0), -h * s]),
              np.array([0.0, 1.0, 0.0])),                      # west edge, inward is east
             (np.column_stack([np.full_like(s, n0), np.full_like(s, e1), -h * s]),
              np.array([0.0, -1.0, 0.0]))]                     # east edge, inward is west
    R = np.eye(3)
    pinhole = CameraModel.from_fov(camera.width, camera.height, np.deg2rad(60.0))
    shift = []
    for points, inward in edges:
        px = camera.project(_to_camera(camera, points, position, R))
        # Offset in metres that moves the image point by about 1.5 px (with margin for the lens).
        step = 1.5 * n0 / camera.fx * 1.6
        for sign, want in ((1.0, True), (-1.0, False)):
            q = camera.project(_to_camera(camera, points + sign * step * inward, position, R))
            ok = camera.in_image(q)
            # Only points that are at least 1.5 px from the edge in the image count.
            far_enough = np.hypot(*(q - px).T) >= 1.5
            sel = ok & far_enough
            assert sel.sum() >= 10
            hit = kind[np.round(q[sel, 1]).astype(int), np.round(q[sel, 0]).astype(int)] == 0
            assert np.all(hit == want)
        shift.append(np.hypot(*(px - pinhole.project(
            _to_camera(pinhole, points, position, R))).T))
    # The lens moves these edges by several pixels, so a pinhole renderer would fail above.
    assert np.max(np.concatenate(shift)) > 5.0


def test_image_has_texture_on_buildings_and_ground_but_not_sky():
    camera = _camera(width=320, height=240)
    city = _City(np.array([[60.0, -30.0, 90.0, 30.0, 40.0]]))
    position = np.array([0.0, 0.0, -30.0])
    R = np.eye(3)
    img = render_frame(camera, city, position, R, haze_m=None)
    kind, _ = CityRenderer(camera, city).cast(position, R)
    assert img.shape == (camera.height, camera.width) and img.dtype == np.uint8
    eig = cv2.cornerMinEigenVal(img.astype(np.float32) / 255.0, 5)
    inner = {k: cv2.erode((kind == k).astype(np.uint8), np.ones((7, 7))) > 0 for k in (-1, -2, 0)}
    assert np.percentile(eig[inner[0]], 90) > 20 * np.percentile(eig[inner[-1]], 90)
    assert np.percentile(eig[inner[-2]], 90) > 20 * np.percentile(eig[inner[-1]], 90)
    rgb = render_frame(camera, city, position, R, color=True)
    assert rgb.shape == (camera.height, camera.width, 3)
    sky = rgb[inner[-1]].astype(float).mean(axis=0)
    assert sky[2] > sky[0] + 20                  # blue sky


def test_texture_is_fixed_to_the_world():
    """A small camera translation moves a ground patch where the geometry says it goes."""
    camera = _camera(width=320, height=240)
    R = rotation_ned_from_body(0.0, -0.6, 0.0)
    p0, p1 = np.array([0.0, 0.0, -50.0]), np.array([1.5, 0.7, -50.0])
    renderer = CityRenderer(camera, None, haze_m=None)
    a, b = renderer.render(p0, R), renderer.render(p1, R)
    ground_point = np.array([[60.0, 5.0, 0.0]])
    xa = camera.project(_to_camera(camera, ground_point, p0, R))[0]
    xb = camera.project(_to_camera(camera, ground_point, p1, R))[0]
    r = 12
    ia, ib = np.round(xa).astype(int), np.round(xb).astype(int)
    patch = a[ia[1] - r:ia[1] + r + 1, ia[0] - r:ia[0] + r + 1].astype(np.float32)
    res = cv2.matchTemplate(b.astype(np.float32), patch, cv2.TM_SQDIFF_NORMED)
    _, _, best, _ = cv2.minMaxLoc(res)
    found = np.array(best) + r
    assert np.hypot(*(found - ib)) <= 1.5
    assert np.hypot(*(xb - xa)) > 3.0            # it did move


def test_filtered_patterns_fade_to_their_mean():
    rng = np.random.default_rng(0)
    u, v = rng.uniform(-500, 500, 20000), rng.uniform(-500, 500, 20000)
    sharp = cell_noise(u, v, np.full_like(u, 0.01), 5.0, 1)
    blurred = cell_noise(u, v, np.full_like(u, 6.0), 5.0, 1)
    assert 0.25 < np.std(sharp) < 0.32          # uniform values: std 1/sqrt(12)
    np.testing.assert_allclose(blurred, 0.5, atol=1e-6)
    assert abs(np.mean(sharp) - 0.5) < 0.01
    p_sharp = pulse_train(u, np.full_like(u, 1e-4), 3.0, 0.2, 0.8)
    p_blur = pulse_train(u, np.full_like(u, 30.0), 3.0, 0.2, 0.8)
    assert set(np.round(p_sharp, 6)) <= {0.0, 1.0}
    np.testing.assert_allclose(p_blur, 0.6, atol=1e-9)


def test_render_frames_writes_pngs_and_index(tmp_path):
    camera = _camera()
    city = _City(np.array([[60.0, -30.0, 90.0, 30.0, 40.0]]))
    t = np.array([0.0, 1 / 30, 2 / 30])
    truth = {"t_s": t, "north_m": 10.0 * t, "east_m": 0 * t, "down_m": np.full(3, -30.0),
             "phi_rad": np.array([0.0, 0.1, 0.2]), "theta_rad": 0 * t, "psi_rad": 0 * t}
    table = render_frames(camera, city, truth, tmp_path)
    assert (tmp_path / "frames.csv").read_text().splitlines()[0] == "frame,t_s,file"
    back = read_frames(tmp_path / "frames.csv")
    np.testing.assert_array_equal(back["frame"], [0, 1, 2])
    np.testing.assert_array_equal(back["t_s"], t)
    assert list(back["file"]) == list(table["file"]) == [f"frames/{k:06d}.png" for k in range(3)]
    img = cv2.imread(str(tmp_path / back["file"][1]), cv2.IMREAD_UNCHANGED)
    R = rotation_ned_from_body(0.1, 0.0, 0.0)
    np.testing.assert_array_equal(img, render_frame(camera, city, [10 / 30, 0, -30.0], R))


def test_bad_input_is_rejected(tmp_path):
    camera = _camera()
    with pytest.raises(ValueError, match="empty"):
        CityRenderer(camera, _City(np.array([[10.0, 0.0, 5.0, 3.0, 10.0]])))
    with pytest.raises(ValueError, match="pose columns"):
        render_frames(camera, None, {"t_s": np.zeros(2)}, tmp_path)
    with pytest.raises(ValueError, match="finite"):
        render_frame(camera, None, [0.0, np.nan, -10.0], np.eye(3))
    (tmp_path / "frames.csv").write_text("frame,time,file\n0,0.0,a.png\n")
    with pytest.raises(ValueError, match="header"):
        read_frames(tmp_path / "frames.csv")
    write_frames(tmp_path / "frames.csv", {"frame": [0, 1], "t_s": [0.0, 0.0],
                                           "file": ["a.png", "b.png"]})
    with pytest.raises(ValueError, match="increasing"):
        read_frames(tmp_path / "frames.csv")


def _brute_force_cast(camera, boxes, position, R):
    """Reference: every pixel's ray against the ground and every box, no culling."""
    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    xn, yn = camera.normalise(np.column_stack([xs.ravel(), ys.ravel()]))
    d = np.column_stack([xn, yn, np.ones_like(xn)]) @ (R @ camera.R_body_camera).T
    t = np.full(len(d), np.inf)
    kind = np.full(len(d), -1)
    with np.errstate(divide="ignore", invalid="ignore"):
        tg = -position[2] / d[:, 2]
        ground = (d[:, 2] > 0) & (position[2] < 0)
        t[ground], kind[ground] = tg[ground], -2
        for m, (n0, e0, n1, e1, h) in enumerate(boxes):
            t1 = (np.array([n0, e0, -h]) - position) / d
            t2 = (np.array([n1, e1, 0.0]) - position) / d
            tin = np.nanmax(np.fmin(t1, t2), axis=1)
            tout = np.nanmin(np.fmax(t1, t2), axis=1)
            hit = (tin <= tout) & (tin > 0) & (tin < t)
            t[hit], kind[hit] = tin[hit], m
    return kind.reshape(camera.height, camera.width), t.reshape(camera.height, camera.width)


@pytest.mark.parametrize("seed", range(4))
def test_culling_matches_brute_force_inside_a_city(seed):
    """Views from street level among buildings, many boxes beside and behind the camera."""
    rng = np.random.default_rng(seed)
    camera = _camera(distortion=[-0.1, 0.01, 0.0, 0.0, 0.0], width=96, height=72)
    n0 = rng.uniform(-300, 300, 40)
    e0 = rng.uniform(-300, 300, 40)
    boxes = np.column_stack([n0, e0, n0 + rng.uniform(10, 60, 40), e0 + rng.uniform(10, 60, 40),
                             rng.uniform(10, 120, 40)])
    renderer = CityRenderer(camera, _City(boxes))
    for _ in range(3):
        position = np.array([*rng.uniform(-200, 200, 2), -rng.uniform(5, 150)])
        R = rotation_ned_from_body(*rng.uniform(-np.pi, np.pi, 3))
        kind, depth = renderer.cast(position, R)
        ref_kind, ref_t = _brute_force_cast(camera, boxes, position, R)
        # Ties at box edges may go either way; everything else must agree exactly.
        differ = kind != ref_kind
        assert differ.mean() < 0.002
        finite = np.isfinite(ref_t)
        np.testing.assert_allclose(depth[finite & ~differ], ref_t[finite & ~differ], rtol=1e-4)


@dataclass
class _CityWithPoints:
    boxes: np.ndarray
    points: np.ndarray
    point_face: np.ndarray


def test_clutter_blob_is_drawn_where_the_point_projects_unless_hidden():
    camera = _camera(width=200, height=150)
    position = np.array([0.0, 0.0, -50.0])
    R = rotation_ned_from_body(0.0, 0.3, 0.0)       # nose up: sky in view
    pts = np.array([[6000.0, 310.0, -2500.0], [6000.0, -900.0, -1800.0]])
    box = np.array([[100.0, -25.0, 110.0, -5.0, 150.0]])    # hides the second point
    city = _CityWithPoints(box, pts, np.array([-1, -1]))
    opts = dict(haze_m=None, blur_sigma_px=0.0)
    with_pts = render_frame(camera, city, position, R, **opts).astype(float)
    without = render_frame(camera, _City(box), position, R, **opts).astype(float)
    dark = np.clip(without - with_pts, 0, None)
    px = camera.project(_to_camera(camera, pts, position, R))
    assert camera.in_image(px).all()
    ys, xs = np.mgrid[0:camera.height, 0:camera.width]
    near0 = np.hypot(xs - px[0, 0], ys - px[0, 1]) < 6
    centroid = np.array([(dark * xs)[near0].sum(), (dark * ys)[near0].sum()]) / dark[near0].sum()
    np.testing.assert_allclose(centroid, px[0], atol=0.1)
    assert dark[near0].max() > 100
    kind, _ = CityRenderer(camera, _City(box)).cast(position, R)
    assert kind[int(round(px[1, 1])), int(round(px[1, 0]))] == 0      # behind the box
    assert dark[np.hypot(xs - px[1, 0], ys - px[1, 1]) < 6].max() == 0
    assert np.all(dark[~near0] == 0)


def test_filtered_texture_matches_a_supersampled_reference_far_away():
    """Far facades (windows smaller than a pixel) agree with a 6 x 6-supersampled render."""
    camera = _camera()
    city = _City(np.array([[400.0, -200.0, 430.0, -120.0, 60.0], [900.0, 50.0, 960.0, 120.0, 90.0]]))
    position = np.array([0.0, 0.0, -40.0])
    R = rotation_ned_from_body(0.1, -0.12, 0.0)
    opts = dict(haze_m=None, blur_sigma_px=0.5)
    ref = CityRenderer(camera, city, supersample=6, **opts).render(position, R).astype(float)
    img = CityRenderer(camera, city, **opts).render(position, R).astype(float)
    point = CityRenderer(camera, city, antialias=False, **opts).render(position, R).astype(float)
    kind, _ = CityRenderer(camera, city).cast(position, R)
    far = cv2.erode((kind == 1).astype(np.uint8), np.ones((3, 3))) > 0
    assert far.sum() > 50
    rms = np.sqrt(np.mean((img - ref)[far] ** 2))
    rms_point = np.sqrt(np.mean((point - ref)[far] ** 2))
    assert rms < 0.3 * rms_point
    assert rms < 6.0                             # grey levels (of 255)
