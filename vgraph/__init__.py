"""vgraph: aircraft angular rates and wind-axis angles from one camera's optical flow."""
__version__ = "0.1.0"
