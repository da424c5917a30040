"""Shared pytest fixtures.

``synthetic_log(**kwargs)``
    Factory: :func:`vgraph.datasets.synthetic.make_synthetic_log` with those keyword arguments (same
    defaults: 30 frames at 30 fps, 300 points, ~100 m/s with rates 0.1-1 rad/s, nose camera
    640x480 60 deg HFOV, no noise, seed 0). Logs are built once per session for each distinct
    set of arguments and handed out as deep copies, so a test may modify what it gets.
    The result is a :class:`vgraph.datasets.synthetic.SyntheticLog` (``camera``, ``tracks``,
    ``truth``, ``path`` None, plus the hidden ``points_ned``, ``R_ned_body``, ``position_ned``,
    ``frame_t_s``, ``omega_body(t)``, ``velocity_body(t)`` and ``eta_paper(frame, ids)``).
``synthetic_log_dir(**kwargs)``
    Factory: the same log written with :func:`vgraph.datasets.flightlog.write_log` into a fresh
    temporary directory; returns ``(directory, log)``.
``rng``
    ``np.random.default_rng(0)``.
"""
import copy

import numpy as np
import pytest

from vgraph.datasets import flightlog
from vgraph.datasets.synthetic import make_synthetic_log


def _key(kwargs):
    def freeze(v):
        if isinstance(v, np.ndarray):
            return ("array", v.shape, v.tobytes())
        if isinstance(v, (list, tuple)):
            return tuple(freeze(x) for x in v)
        if callable(v) or not isinstance(v, (int, float, str, bool, type(None))):
            return ("id", id(v))
        return v
    return tuple(sorted((k, freeze(v)) for k, v in kwargs.items()))


@pytest.fixture(scope="session")
def _synthetic_cache():
    return {}


@pytest.fixture
def synthetic_log(_synthetic_cache):
    """Factory of synthetic logs with known truth; see the module docstring."""
    def make(**kwargs):
        key = _key(kwargs)
        if key not in _synthetic_cache:
            # Keep the arguments alive so ids in the key cannot be reused by other objects.
            _synthetic_cache[key] = (make_synthetic_log(**kwargs), kwargs)
        return copy.deepcopy(_synthetic_cache[key][0])
    return make


@pytest.fixture
def synthetic_log_dir(synthetic_log, tmp_path_factory):
    """Factory writing a synthetic log to a fresh directory; returns ``(directory, log)``."""
    def make(**kwargs):
        log = synthetic_log(**kwargs)
        directory = tmp_path_factory.mktemp("log")
        flightlog.write_log(directory, log)
        return directory, log
    return make


@pytest.fixture
def rng():
    """Seeded generator for test data."""
    return np.random.default_rng(0)
