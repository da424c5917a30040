"""Choosing a well-spread subset of a frame's features.

Logs can carry thousands of features per frame; the estimators need a few hundred, spread over
the image (rates and the FOE are best conditioned by a wide field). The image is cut into a grid
of bins over the features' extent and features are taken round-robin across the bins, in an
order of preference within each bin.

The default preference is a seeded pseudo-random key per track, the same at every frame, not
the frame's own flow: preferring the largest measured flow picks features whose noise happens to
lengthen their flow, and biases the estimate (docs/tuning.md#feature-selection). Parallax is
favoured where it is unbiased: the whitened Eq. 38 residual weighs each feature by its
translational flow squared, the maximum-likelihood weighting. Keeping a track from frame to
frame also keeps the graph's consecutive frames looking at the same scene. Pass ``score`` to
prefer something else (the paper's parallax step ranks by parallax after the rates are known).
"""
import numpy as np

from .flow import FrameFlow


def track_key(track_id, seed=0):
    """A pseudo-random preference in [0, 1) per track, the same at every frame for a seed.

    Parameters
    ----------
    track_id : array, shape (N,), int
    seed : int

    Returns
    -------
    key : array, shape (N,)
    """
    # splitmix64 of (id, seed): independent of anything measured, stable across frames
    with np.errstate(over="ignore"):
        z = np.asarray(track_id).astype(np.uint64) + np.uint64(0x9E3779B97F4A7C15) \
            * np.uint64(seed + 1)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(float) / float(1 << 53)


def select_features(flow, max_features, rng_seed=0, bins=(8, 8), score=None):
    """Indices of at most ``max_features`` features of ``flow``, spread over the image.

    Parameters
    ----------
    flow : FrameFlow
        One frame's features (paper image axes).
    max_features : int or None
        How many to keep; None keeps every usable feature.
    rng_seed : int
        Seed of the per-track preference key and of the tie-break between features of equal
        score (the result is deterministic for a given seed).
    bins : (int, int)
        Grid of bins over the features' extent in ``(mu, nu)``.
    score : array, shape (N,), optional
        Preference within a bin, larger first; default :func:`track_key` of the track ids
        (see the module docstring for why not the flow).

    Returns
    -------
    index : array, shape (K,), int
        Increasing indices into the frame's features; features with non-finite position, flow
        or score are never selected. Every occupied bin is represented when ``max_features`` is
        at least the number of occupied bins.
    """
    if not isinstance(flow, FrameFlow):
        raise TypeError(f"flow must be a FrameFlow, got {type(flow).__name__}")
    nb = np.asarray(bins)
    if nb.shape != (2,) or not np.issubdtype(nb.dtype, np.integer) or np.any(nb < 1):
        raise ValueError(f"bins must be two positive integers, got {bins!r}")
    if max_features is not None:
        if isinstance(max_features, bool) or not isinstance(max_features, (int, np.integer)) \
                or max_features < 1:
            raise ValueError(
                f"max_features must be a positive integer or None, got {max_features!r}")
    mu, nu = np.asarray(flow.mu, dtype=float), np.asarray(flow.nu, dtype=float)
    md, nd = np.asarray(flow.mu_dot, dtype=float), np.asarray(flow.nu_dot, dtype=float)
    if score is None:
        score = track_key(flow.track_id, rng_seed)
    score = np.asarray(score, dtype=float)
    if score.shape != mu.shape:
        raise ValueError(f"score must have one value per feature ({mu.size}), got {score.shape}")
    usable = np.flatnonzero(np.isfinite(mu) & np.isfinite(nu) & np.isfinite(md)
                            & np.isfinite(nd) & np.isfinite(score))
    if max_features is None or usable.size <= max_features:
        return usable
    m, v, s = mu[usable], nu[usable], score[usable]

    def bin_of(x, n):
        lo, hi = x.min(), x.max()
        if hi <= lo:
            return np.zeros(x.size, dtype=int)
        return np.minimum(((x - lo) / (hi - lo) * n).astype(int), n - 1)

    b = bin_of(m, int(nb[0])) * int(nb[1]) + bin_of(v, int(nb[1]))
    tie = np.random.default_rng(rng_seed).random(usable.size)
    # order within each bin: score descending, random tie-break
    order = np.lexsort((tie, -s, b))
    b_sorted = b[order]
    first = np.r_[0, np.flatnonzero(np.diff(b_sorted)) + 1]
    rank = np.arange(order.size) - np.repeat(first, np.diff(np.r_[first, order.size]))
    rank_of = np.empty(order.size, dtype=int)
    rank_of[order] = rank
    # round-robin: all bins' rank-0 features (best score first), then rank 1, ...
    pick = np.lexsort((tie, -s, rank_of))[:max_features]
    return np.sort(usable[pick])
