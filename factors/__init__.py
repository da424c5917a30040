"""Measurement models of vgraph: the optical-flow model, FOE and wind-angle maths, and the
GTSAM factors built on them. Depends on nothing else of vgraph's."""
