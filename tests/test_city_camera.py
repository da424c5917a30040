"""The city along the path, what the camera sees (projection, occlusion, facing), tracks, noise."""
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from vgraph.datasets.camera import CameraModel
from vgraph.datasets.city import FACE_NORMALS, FACES_PER_BOX, City, build_city, face_points
from vgraph.datasets.flight import simulate_flight
from vgraph.datasets.observe import (add_pixel_noise, assign_track_ids, observe_flight,
                              segments_blocked, visible_points)
from vgraph.datasets.scenario import load_scenario

NOSE = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


@pytest.fixture(scope="module")
def paper():
    scenario = load_scenario("paper")
    truth = simulate_flight(scenario)
    return scenario, truth, build_city(scenario, truth)


def _level_north():
    """Body-to-NED rotation of a level aircraft heading north."""
    return np.eye(3)


def _city(boxes, points, point_face):
    return City(boxes=np.asarray(boxes, float).reshape(-1, 5), points=np.asarray(points, float),
                point_face=np.asarray(point_face, int))


def test_city_is_reproducible_and_clear_of_the_path(paper):
    scenario, truth, city = paper
    again = build_city(scenario, truth)
    np.testing.assert_array_equal(city.boxes, again.boxes)
    np.testing.assert_array_equal(city.points, again.points)
    assert len(city.boxes) > 20
    # No building within the clearance of any sampled position (3-D distance to the box).
    p = np.column_stack([truth["north_m"], truth["east_m"], -truth["down_m"]])
    lo = np.column_stack([city.boxes[:, :2], np.zeros(len(city.boxes))])
    hi = np.column_stack([city.boxes[:, 2:4], city.boxes[:, 4]])
    gap = np.maximum(lo[:, None] - p[None], 0) + np.maximum(p[None] - hi[:, None], 0)
    assert np.linalg.norm(gap, axis=-1).min() > scenario.environment.city.clearance_m


def test_face_points_lie_on_their_faces_on_a_50ft_grid():
    box = np.array([10.0, -20.0, 70.0, 25.0, 48.0])
    pts, face = face_points(box, 15.24)
    lo = np.array([box[0], box[1], -box[4]])
    hi = np.array([box[2], box[3], 0.0])
    fixed = {0: (0, lo[0]), 1: (0, hi[0]), 2: (1, lo[1]), 3: (1, hi[1]), 4: (2, lo[2])}
    for k in range(FACES_PER_BOX):
        axis, value = fixed[k]
        on = pts[face == k]
        assert len(on) > 0
        np.testing.assert_allclose(on[:, axis], value)
        # Strictly inside the face in the other two axes (off the edges).
        others = [a for a in range(3) if a != axis]
        assert np.all((on[:, others] > lo[others]) & (on[:, others] < hi[others]))
        # Grid spacing close to 50 ft.
        for a in others:
            u = np.unique(np.round(on[:, a], 9))
            if len(u) > 1:
                assert np.all(np.abs(np.diff(u) - 15.24) < 0.5 * 15.24)


def test_simulated_tracks_reproject_exactly_from_truth(paper):
    scenario, truth, city = paper
    cam = scenario.camera
    frames = np.arange(0, len(truth["t_s"]), 40)
    sub = {k: v[frames] for k, v in truth.items()}
    obs = observe_flight(city, sub, cam)
    assert len(obs["frame"]) > 100
    for k in np.unique(obs["frame"]):
        sel = obs["frame"] == k
        R = Rotation.from_euler("ZYX", [sub["psi_rad"][k], sub["theta_rad"][k],
                                        sub["phi_rad"][k]]).as_matrix()
        pos = np.array([sub["north_m"][k], sub["east_m"][k], sub["down_m"][k]])
        p_cam = (city.points[obs["point"][sel]] - pos) @ R @ cam.R_body_camera
        assert np.all(p_cam[:, 2] > 0)
        px = cam.fx * p_cam[:, 0] / p_cam[:, 2] + cam.cx
        py = cam.fy * p_cam[:, 1] / p_cam[:, 2] + cam.cy
        np.testing.assert_allclose(obs["x_px"][sel], px, atol=1e-6)
        np.testing.assert_allclose(obs["y_px"][sel], py, atol=1e-6)
        assert np.all(cam.in_image(np.column_stack([px, py])))


def test_camera_sees_enough_features_through_the_manoeuvre(paper):
    scenario, truth, city = paper
    frames = np.arange(0, len(truth["t_s"]), 15)
    sub = {k: v[frames] for k, v in truth.items()}
    n = np.bincount(observe_flight(city, sub, scenario.camera)["frame"], minlength=len(frames))
    assert n.min() >= 20
    inverted = np.abs(sub["phi_rad"]) > np.deg2rad(170)
    assert inverted.any() and n[inverted].min() >= 20


def test_a_box_in_front_hides_a_point():
    cam = CameraModel.from_fov(R_body_camera=NOSE)
    target = np.array([[200.0, 0.0, 0.0]])  # ground point straight ahead, below the camera
    pos = np.array([0.0, 0.0, -20.0])
    clear = _city(np.zeros((0, 5)), target, [-1])
    idx, _ = visible_points(clear, pos, _level_north(), cam)
    assert list(idx) == [0]
    wall = [[100.0, -10.0, 110.0, 10.0, 30.0]]  # between camera and point
    hidden = _city(wall, target, [-1])
    idx, _ = visible_points(hidden, pos, _level_north(), cam)
    assert len(idx) == 0
    beside = _city([[100.0, 30.0, 110.0, 50.0, 30.0]], target, [-1])  # off the line of sight
    idx, _ = visible_points(beside, pos, _level_north(), cam)
    assert list(idx) == [0]


def test_segments_blocked_slab_cases():
    box = [[10.0, -1.0, 12.0, 1.0, 5.0]]
    origin = np.array([0.0, 0.0, -2.0])
    targets = np.array([[20.0, 0.0, -2.0],   # straight through
                        [11.0, 0.0, -2.0],   # ends inside the box
                        [8.0, 0.0, -2.0],    # stops short
                        [20.0, 0.0, -10.0],  # passes over the roof
                        [20.0, 5.0, -2.0]])  # passes beside
    np.testing.assert_array_equal(segments_blocked(origin, targets, box),
                                  [True, True, False, False, False])


def test_back_faces_are_absent_and_front_faces_seen():
    cam = CameraModel.from_fov(R_body_camera=NOSE)
    box = np.array([300.0, -40.0, 340.0, 40.0, 60.0])
    pts, face = face_points(box, 15.24)
    city = _city([box], pts, face)
    pos = np.array([0.0, 0.0, -30.0])
    idx, _ = visible_points(city, pos, _level_north(), cam)
    seen = set(face[idx])
    assert 0 in seen                # the north_min wall faces the camera
    # The far wall faces away; its own box is not tested as an occluder, so this is the
    # facing test at work.
    assert 1 not in seen
    assert 2 not in seen and 3 not in seen  # side walls are edge-on (normal across the view)
    assert 4 not in seen            # roof above the camera faces away
    # From above the roof faces the camera.
    idx, _ = visible_points(city, np.array([0.0, 0.0, -200.0]),
                            Rotation.from_euler("ZYX", [0, -0.5, 0]).as_matrix(), cam)
    assert 4 in set(face[idx]) and 1 not in set(face[idx])


def test_facing_test_uses_outward_normals():
    assert FACE_NORMALS.shape == (FACES_PER_BOX, 3)
    cam = CameraModel.from_fov(R_body_camera=NOSE)
    box = np.array([300.0, -40.0, 340.0, 40.0, 60.0])
    pts, face = face_points(box, 15.24)
    city = _city([box], pts, face)
    # Looking back south from beyond the box: only the north_max wall is seen.
    R_south = Rotation.from_euler("ZYX", [np.pi, 0, 0]).as_matrix()
    idx, _ = visible_points(city, np.array([700.0, 0.0, -30.0]), R_south, cam)
    assert set(face[idx]) == {1}


def test_track_ids_are_never_reused():
    # Point 7 seen in frames 0-2, lost in 3, back in 4-5; point 3 seen throughout.
    frame = np.array([0, 0, 1, 1, 2, 2, 3, 4, 4, 5, 5])
    point = np.array([3, 7, 3, 7, 3, 7, 3, 3, 7, 3, 7])
    tid = assign_track_ids(frame, point)
    assert len(set(tid[point == 3])) == 1
    ids7 = tid[point == 7]
    assert len(set(ids7[:3])) == 1 and len(set(ids7[3:])) == 1 and ids7[0] != ids7[3]
    assert tid[point == 3][0] not in ids7


def test_track_ids_in_a_simulated_flight(paper):
    scenario, truth, city = paper
    sub = {k: v[:90] for k, v in truth.items()}
    obs = observe_flight(city, sub, scenario.camera)
    tid = assign_track_ids(obs["frame"], obs["point"])
    for t in np.unique(tid)[::25]:
        sel = tid == t
        assert len(np.unique(obs["point"][sel])) == 1  # one point per track
        f = obs["frame"][sel]
        np.testing.assert_array_equal(f, np.arange(f[0], f[0] + len(f)))  # consecutive frames
    # A (frame, track) pair appears once.
    assert len(set(zip(obs["frame"], tid))) == len(tid)


@pytest.mark.parametrize("kind", ["uniform", "gaussian"])
def test_pixel_noise_bound_and_seed(kind):
    rng = np.random.default_rng(0)
    x, y = rng.uniform(0, 640, 5000), rng.uniform(0, 480, 5000)
    nx, ny = add_pixel_noise(x, y, 0.5, kind=kind, seed=3)
    dx, dy = nx - x, ny - y
    if kind == "uniform":
        assert np.max(np.abs(dx)) <= 0.5 and np.max(np.abs(dy)) <= 0.5
        assert np.max(np.abs(dx)) > 0.45  # fills its bound
        np.testing.assert_allclose(np.std(dx), 0.5 / np.sqrt(3), rtol=0.05)
    else:
        np.testing.assert_allclose([np.std(dx), np.std(dy)], 0.5, rtol=0.05)
    again = add_pixel_noise(x, y, 0.5, kind=kind, seed=3)
    np.testing.assert_array_equal(again[0], nx)
    assert not np.array_equal(add_pixel_noise(x, y, 0.5, kind=kind, seed=4)[0], nx)
    with pytest.raises(ValueError, match="noise_px"):
        add_pixel_noise(x, y, -1.0)
    with pytest.raises(ValueError, match="uniform.*gaussian"):
        add_pixel_noise(x, y, 0.5, kind="laplace")


def test_distorted_camera_projects_through_its_lens(paper):
    scenario, truth, city = paper
    cam = CameraModel.from_fov(R_body_camera=NOSE, distortion=np.array([-0.2, 0.05, 0, 0, 0]))
    k = 30
    R = Rotation.from_euler("ZYX", [truth["psi_rad"][k], truth["theta_rad"][k],
                                    truth["phi_rad"][k]]).as_matrix()
    pos = np.array([truth["north_m"][k], truth["east_m"][k], truth["down_m"][k]])
    idx, px = visible_points(city, pos, R, cam)
    assert len(idx) > 50
    p_cam = (city.points[idx] - pos) @ R @ NOSE
    np.testing.assert_allclose(px, cam.project(p_cam), atol=1e-9)
    assert np.all(cam.in_image(px))
    # Barrel distortion pulls the edges in: it sees points an ideal lens would not.
    ideal, _ = visible_points(city, pos, R, CameraModel.from_fov(R_body_camera=NOSE))
    assert len(set(idx) - set(ideal)) > 0
