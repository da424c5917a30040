"""Temporary: removed at merge."""
from vgraph.frame.parallax import fit_foe  # noqa: F401
