"""Temporary: removed at merge."""
from vgraph.frame import MAX_WIND_SIGMA_RAD, solve_j3_rates  # noqa: F401
