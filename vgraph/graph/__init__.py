"""Factor-graph estimators of body rates and wind-axis angles over a whole log (Eq. 38 in time).

Two stages, as the paper's Method 3, each a chain over the frames:

1. **Rates** (:mod:`~vgraph.graph.rates`): per frame the body rates ``W(k)`` and the
   translation direction ``T(k)``, one Eq. 38 factor per selected feature, chained by random
   walks (:mod:`~vgraph.graph.priors`).
2. **Wind-axis angles** (:mod:`~vgraph.graph.wind_angles`): per frame ``A(k) = (alpha, beta)``
   from flow lines with stage one's rotational flow removed, chained by a random walk; the
   reported covariance includes stage one's rate uncertainty.

Per-feature noise is physical: the tracks' pixel noise is flow noise, given or estimated from
the log (:mod:`~vgraph.graph.noise`). Initial values: :mod:`~vgraph.graph.initial`. The
estimators (:mod:`~vgraph.graph.estimators`) run one skeleton over three backends
(:mod:`~vgraph.graph.backends`): :class:`SmootherEstimator` (batch, offline),
:class:`IncrementalEstimator` (iSAM2) and :class:`FixedLagEstimator` (causal).

Frames with fewer than ``min_features`` usable features keep their keys: the random walks carry
rates and angles across them, their status is ``prior_only``. Frames with rates but fewer than
``min_wind_features`` parallax features, or an alpha or beta sigma above ``max_wind_sigma_rad``,
get status ``no_parallax``: rates and all sigmas kept, alpha and beta NaN, in every mode.
Parameters and the measurements behind their defaults: :class:`GraphParameters`,
docs/tuning.md#factor-graph.
"""
from .estimators import (ESTIMATORS, FixedLagEstimator, GraphEstimator, IncrementalEstimator,
                         SmootherEstimator)
from .parameters import (DEFAULT_CHORD_LAG_S, DEFAULT_VALLEY_SEARCH_DEG, MIN_PIXEL_NOISE_PX,
                         GraphParameters)
from .prepare import PreparedLog, prepare_log
from .wind_angles import WindAngleStage

__all__ = ["DEFAULT_CHORD_LAG_S", "DEFAULT_VALLEY_SEARCH_DEG", "ESTIMATORS", "FixedLagEstimator",
           "GraphEstimator", "GraphParameters", "IncrementalEstimator", "MIN_PIXEL_NOISE_PX",
           "PreparedLog", "SmootherEstimator", "WindAngleStage", "prepare_log"]
