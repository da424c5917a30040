"""The paper's per-frame estimators J1, J2 and J3 (Eqs. 25-41): every frame solved on its own.

All three work in the paper's camera axes and report body rates and body wind-axis angles. Each
is a global search on a small grid followed by Levenberg-Marquardt with exact Jacobians to tight
tolerances; the minimisers are those of the paper's costs, only the algebra differs:

* :mod:`~vgraph.frame.j3` (Eqs. 36-41): rates and FOE from Eq. 38 alone, then the parallax step
  (:mod:`~vgraph.frame.parallax`, Eqs. 27-31) for alpha, beta;
* :mod:`~vgraph.frame.j2` (Eqs. 32-35): rates and velocity at the trim speed;
* :mod:`~vgraph.frame.j1` (Eqs. 25-26): rates, velocity and depths, the depths eliminated in
  closed form (the whitened Eq. 38), then the parallax step.

Beside them, :mod:`~vgraph.frame.mle` is the per-frame maximum-likelihood solve (not one of the
paper's costs): :data:`ALL_METHODS` names all four, :data:`METHODS` the paper's three.

J2 and J3 share the bilinear form of Eq. 38 (:mod:`~vgraph.frame.gram`); the residuals LM runs
on are in :mod:`~vgraph.frame.residuals`, the direction parametrisations in
:mod:`~vgraph.frame.directions`, the sigmas in :mod:`~vgraph.frame.uncertainty`, the small LM in
:mod:`~vgraph.frame.least_squares`, the settings in :mod:`~vgraph.frame.options` and the entry
points (statuses) in :mod:`~vgraph.frame.solve`.
"""
from .gram import foe_gram
from .j1 import j1_cost
from .j2 import j2_cost
from .j3 import j3_cost
from .options import MAX_WIND_SIGMA_RAD, FrameOptions, frame_options
from .parallax import fit_foe, foe_sensitivity
from .solution import FrameSolution
from .solve import (ALL_METHODS, DEFAULT_MAX_FEATURES, METHODS, MIN_FEATURES, solve_frame,
                    solve_frame_details, solve_j3_rates, solve_log)

__all__ = ["ALL_METHODS", "DEFAULT_MAX_FEATURES", "FrameOptions", "FrameSolution",
           "MAX_WIND_SIGMA_RAD", "METHODS", "MIN_FEATURES", "fit_foe", "foe_gram",
           "foe_sensitivity", "frame_options", "j1_cost", "j2_cost", "j3_cost", "solve_frame",
           "solve_frame_details", "solve_j3_rates", "solve_log"]
