"""Feature selection: spread over the image, an unbiased per-track preference, determinism."""
import numpy as np
import pytest

from vgraph.feature_selection import select_features, track_key
from vgraph.flow import FrameFlow


def _flow(rng, n):
    mu, nu = rng.uniform(-0.4, 0.4, n), rng.uniform(-0.5, 0.5, n)
    md, nd = rng.normal(size=n), rng.normal(size=n)
    return FrameFlow(3, 0.1, np.arange(n), mu, nu, md, nd)


def _bins(flow, index, nb=(8, 8)):
    def b(x, n):
        lo, hi = x.min(), x.max()
        return np.minimum(((x - lo) / (hi - lo) * n).astype(int), n - 1)
    allb = b(flow.mu, nb[0]) * nb[1] + b(flow.nu, nb[1])
    return allb, allb[index]


def test_every_occupied_bin_represented_and_best_of_each_first():
    rng = np.random.default_rng(0)
    flow = _flow(rng, 2000)
    # a dense cluster that a top-N-by-flow choice would over-sample
    flow.mu[:1500] = rng.uniform(0.3, 0.4, 1500)
    flow.nu[:1500] = rng.uniform(0.4, 0.5, 1500)
    allb, _ = _bins(flow, np.arange(2000))
    occupied = np.unique(allb)
    mag = np.hypot(flow.mu_dot, flow.nu_dot)
    for score in (None, mag):
        idx = select_features(flow, occupied.size, score=score)
        _, chosen = _bins(flow, idx)
        assert set(chosen) == set(occupied)
        pref = track_key(flow.track_id) if score is None else score
        for b in occupied:  # the one pick of each bin is its most preferred
            members = np.flatnonzero(allb == b)
            assert idx[chosen == b][0] == members[np.argmax(pref[members])]
    idx = select_features(flow, 150)
    assert idx.size == 150 and np.unique(idx).size == 150
    _, chosen = _bins(flow, idx)
    assert set(chosen) == set(occupied)
    # the cluster bin(s) get no more than their round-robin share
    counts = np.bincount(chosen)
    assert counts.max() <= int(np.ceil(150 / occupied.size)) + 1


def test_deterministic_and_seeded_tie_break():
    rng = np.random.default_rng(1)
    flow = _flow(rng, 500)
    a = select_features(flow, 60, rng_seed=3)
    np.testing.assert_array_equal(a, select_features(flow, 60, rng_seed=3))
    flow.mu_dot[:] = 1.0  # equal flows: the seed decides
    flow.nu_dot[:] = 0.0
    b1, b2 = select_features(flow, 60, rng_seed=0), select_features(flow, 60, rng_seed=1)
    ties = select_features(flow, 60, rng_seed=0, score=np.ones(500))
    assert not np.array_equal(ties, select_features(flow, 60, rng_seed=1, score=np.ones(500)))
    np.testing.assert_array_equal(b1, select_features(flow, 60, rng_seed=0))
    assert not np.array_equal(b1, b2)


def test_keeps_all_when_fewer_and_skips_non_finite():
    rng = np.random.default_rng(2)
    flow = _flow(rng, 40)
    np.testing.assert_array_equal(select_features(flow, 100), np.arange(40))
    np.testing.assert_array_equal(select_features(flow, None), np.arange(40))
    flow.nu_dot[7] = np.nan
    idx = select_features(flow, 39)
    assert 7 not in idx and idx.size == 39
    assert 7 not in select_features(flow, 10)


def test_custom_score_prefers_it():
    rng = np.random.default_rng(3)
    flow = _flow(rng, 300)
    score = np.zeros(300)
    score[::10] = 1.0
    idx = select_features(flow, 30, bins=(1, 1), score=score)
    np.testing.assert_array_equal(idx, np.arange(0, 300, 10))


def test_bad_input():
    rng = np.random.default_rng(4)
    flow = _flow(rng, 10)
    with pytest.raises(ValueError, match="max_features"):
        select_features(flow, 0)
    with pytest.raises(ValueError, match="bins"):
        select_features(flow, 5, bins=(0, 3))
    with pytest.raises(ValueError, match="score"):
        select_features(flow, 5, score=np.ones(3))
    with pytest.raises(TypeError, match="FrameFlow"):
        select_features({"mu": []}, 5)


def test_default_choice_is_the_same_tracks_from_frame_to_frame():
    rng = np.random.default_rng(5)
    flow = _flow(rng, 800)
    later = flow.subset(rng.permutation(800)[:700])  # some tracks gone, order shuffled
    later.mu_dot = rng.normal(size=700)              # new flows: they must not matter
    first = set(flow.track_id[select_features(flow, 100, bins=(1, 1))])
    second = set(later.track_id[select_features(later, 100, bins=(1, 1))])
    assert len(first & second) >= 80  # ~700/800 of the first choice survive


def test_default_choice_does_not_select_on_noise():
    # Features with equal true flow and noisy measurements: preferring the largest measured
    # flow keeps those whose noise lengthens it (biased); the default keeps noise centred.
    rng = np.random.default_rng(6)
    n, trials = 2000, 20
    bias_default, bias_by_flow = [], []
    for _ in range(trials):
        flow = _flow(rng, n)
        noise = rng.normal(scale=0.3, size=n)
        flow.mu_dot = 1.0 + noise
        flow.nu_dot = np.zeros(n)
        mag = np.hypot(flow.mu_dot, flow.nu_dot)
        bias_default.append(noise[select_features(flow, 400)].mean())
        bias_by_flow.append(noise[select_features(flow, 400, score=mag)].mean())
    standard_error = 0.3 / np.sqrt(400 * trials)
    assert abs(np.mean(bias_default)) < 4 * standard_error
    assert np.mean(bias_by_flow) > 0.2  # the selection bias the default avoids
