"""The track screening: a static point's track passes, a drifting one is found."""
import numpy as np
import pytest
from scipy import stats

from vgraph.graph.screening import (TRACK_FALSE_ALARM, TrackLedger, chi2_quantile)


@pytest.mark.parametrize("dof", [1.0, 2.0, 5.0, 30.0, 300.0])
def test_chi2_quantile_matches_scipy(dof):
    exact = stats.chi2.ppf(1.0 - TRACK_FALSE_ALARM, dof)
    got = chi2_quantile(dof)
    if dof >= 30:
        assert got == pytest.approx(exact, rel=0.01)
    else:  # conservative, and not by much
        assert exact <= got <= 1.08 * exact


def _central_difference_z(rng, n_tracks, n_frames):
    """Unit-variance residuals as central differences of iid positions make them: flows two
    frames apart share a position (correlation -1/2)."""
    x = rng.normal(size=(n_tracks, n_frames + 2))
    return (x[:, 2:] - x[:, :-2]) / np.sqrt(2.0)


def test_static_tracks_pass_at_the_stated_false_alarm_rate():
    rng = np.random.default_rng(0)
    ledger = TrackLedger()
    n_tracks = 20000
    lengths = rng.integers(1, 120, size=n_tracks)
    z = _central_difference_z(rng, n_tracks, 120)
    for k in range(120):
        alive = np.flatnonzero(lengths > k)
        ledger.add(alive, z[alive, k])
    found = ledger.inconsistent()
    # 1e-4 per track: about 2 of 20000; 20 would mean the distribution is wrong
    assert len(found) <= 20


def test_a_drift_at_the_noise_per_frame_is_found_over_the_life():
    rng = np.random.default_rng(1)
    ledger = TrackLedger()
    z = _central_difference_z(rng, 200, 60)
    z[:20] += 1.3  # 20 tracks off by 1.3 sigma at every frame: none stands out in a frame
    for k in range(60):
        ledger.add(np.arange(200), z[:, k])
    found = ledger.inconsistent()
    assert set(range(20)) <= found
    assert len(found - set(range(20))) == 0


def test_only_the_tracks_asked_are_tested():
    ledger = TrackLedger()
    ledger.add(np.array([1, 2]), np.array([50.0, 0.1]))
    assert ledger.inconsistent() == {1}
    assert ledger.inconsistent(np.array([2, 3])) == set()
    ledger.add(np.array([3]), np.array([np.nan]))  # a non-finite residual is no evidence
    assert ledger.inconsistent(np.array([3])) == set()


def test_a_ledger_slots_tracks_in_order_of_first_appearance():
    """TrackLedger's slots as a dict.setdefault id by id gives them (repeats within one add,
    ids seen in an earlier add), and its sums those of adding row by row."""
    rng = np.random.default_rng(0)
    ledger, slots, sums = TrackLedger(), {}, {}
    for _ in range(3):
        ids = rng.integers(0, 3000, size=5000)
        z = rng.normal(size=5000)
        ledger.add(ids, z)
        for i, x in zip(ids.tolist(), z.tolist()):
            slots.setdefault(i, len(slots))
            sums[i] = sums.get(i, 0.0) + x * x
    assert list(ledger.slot.items()) == list(slots.items())
    for i, at in slots.items():
        assert ledger.sum_sq[at] == pytest.approx(sums[i], rel=1e-12)
    unseen = ledger._slots(np.array([5000, next(iter(slots))]), grow=False)
    assert unseen.tolist() == [-1, 0]


def test_a_fast_turning_track_has_its_truncation_in_its_sigma():
    """Flows whose second difference is far above the noise (a near point turning fast) get a
    factor below 1; a steady track and a lone flow keep 1."""
    from vgraph.flow import FrameFlow
    from vgraph.graph.screening import truncation_factors

    sigma = 0.01
    flows = []
    for k in range(10):
        t = k / 30.0
        ids = np.array([1, 2]) if k < 9 else np.array([1, 2, 3])
        mu_dot = np.array([0.1, 0.1 + 50.0 * t ** 2] + ([0.2] if k == 9 else []))
        flows.append(FrameFlow(k, t, ids, np.zeros(len(ids)), np.zeros(len(ids)), mu_dot,
                               np.zeros(len(ids))))
    ids, factor = truncation_factors(flows, sigma)
    assert ids.tolist() == [1, 2, 3]
    assert factor[0] == 1.0 and factor[2] == 1.0
    # second difference 100 dt^2 = 0.111: truncation 0.0185, sigma 0.01
    assert factor[1] == pytest.approx(sigma / np.hypot(sigma, 100.0 / 900.0 / 6.0), rel=0.05)


def test_a_second_screening_takes_tracks_back():
    """Leaving out {1, 2} then only {2} gives the frames of leaving out {2} alone."""
    from vgraph.datasets.camera import CameraModel
    from vgraph.graph import GraphParameters
    from vgraph.graph.prepare import prepare_log
    from vgraph.synthetic_flow import random_frame

    rng = np.random.default_rng(3)
    flows = []
    for k in range(3):
        f, _ = random_frame(rng, np.eye(3), np.zeros(3), np.array([0.0, 0.0, 50.0]), 20,
                            frame=k, t_s=k / 30.0)
        flows.append(f)
    log = prepare_log(flows, CameraModel.from_fov(), GraphParameters(pixel_noise_px=0.3))
    twice = log.without_tracks({1, 2}).without_tracks({2})
    once = log.without_tracks({2})
    for a, b in zip(twice.frames, once.frames):
        assert a.flow.track_id.tolist() == b.flow.track_id.tolist()
        assert 1 in a.flow.track_id and 2 not in a.flow.track_id
    assert twice.left_out == once.left_out == [1, 1, 1]



def _frames_with_bias(bias_per_s, n=200, noise=0.002, seed=4):
    """A prepared log of 3 noisy random frames (Eq. 38 exact plus Gaussian flow noise, 1/s),
    with tracks 0-59 left out and their flow moved by ``bias_per_s`` (normalised units per s,
    along mu) in every frame; and the truth (omega_body, t_cam)."""
    from dataclasses import replace

    from vgraph.datasets.camera import CameraModel
    from vgraph.graph import GraphParameters
    from vgraph.graph.prepare import prepare_log
    from vgraph.synthetic_flow import random_frame

    rng = np.random.default_rng(seed)
    omega, V = np.array([0.05, -0.02, 0.01]), np.array([0.0, 0.0, 100.0])
    flows = []
    for k in range(3):
        f, _ = random_frame(rng, np.eye(3), omega, V, n, flow_noise=noise, frame=k,
                            t_s=k / 30.0)
        bad = f.track_id < 60
        flows.append(replace(f, mu_dot=f.mu_dot + bias_per_s * bad))
    log = prepare_log(flows, CameraModel.from_fov(), GraphParameters(max_features=400))
    log = replace(log, sigma_flow=noise).without_tracks(set(range(60)))
    return log, omega, V / np.linalg.norm(V)


def test_consistent_left_out_tracks_do_not_contaminate_a_frame():
    """Tracks left out though consistent with the motion (a false alarm, a slow drift) move
    the frame's solution by no more than chance: below the 0.999 quantile of chi-square(5)."""
    from vgraph.graph.screening import CONTAMINATED_CHI2, contaminated, contamination_shift

    log, omega, t = _frames_with_bias(0.0)
    assert log.left_out[1] == 60
    shift = contamination_shift(log, 1, omega, t, log.sigma_flow)
    assert 0.0 <= shift < CONTAMINATED_CHI2
    assert not contaminated(log, 1, omega, t, log.sigma_flow)


def test_left_out_tracks_that_would_move_a_frame_contaminate_it():
    """Left-out tracks whose flow is 10 noise sigmas off (a fast drift) would pull the frame's
    rates far beyond its noise: the frame is contaminated. Frames with nothing left out, or
    without a direction, never are."""
    from vgraph.graph.screening import CONTAMINATED_CHI2, contaminated, contamination_shift

    log, omega, t = _frames_with_bias(0.02)
    assert contamination_shift(log, 1, omega, t, log.sigma_flow) > 3 * CONTAMINATED_CHI2
    assert contaminated(log, 1, omega, t, log.sigma_flow)
    assert not contaminated(log, 1, omega, None, log.sigma_flow)
    clean = log.without_tracks(set())
    assert clean.left_out_mask[1] is None
    assert not contaminated(clean, 1, omega, t, log.sigma_flow)
