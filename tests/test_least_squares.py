"""The small Levenberg-Marquardt and the fast small solves of vgraph.frame.least_squares."""
import numpy as np
import pytest

from vgraph.frame import least_squares
from vgraph.frame.least_squares import levenberg_marquardt, solve_small


def test_levenberg_marquardt_on_a_known_fit():
    """The small LM: an exponential fit from a poor start reaches the exact parameters (1e-10);
    with too few iterations it says it did not converge."""
    t = np.linspace(0.0, 2.0, 30)
    y = 2.0 * np.exp(-1.3 * t) + 0.5

    def residual(x, jac):
        e = np.exp(-x[1] * t)
        r = x[0] * e + x[2] - y
        return r, (np.column_stack([e, -x[0] * t * e, np.ones_like(t)]) if jac else None)

    res = levenberg_marquardt(residual, [0.1, 5.0, 0.0])
    assert res.converged and res.cost < 1e-20
    np.testing.assert_allclose(res.x, [2.0, 1.3, 0.5], atol=1e-10)
    assert not levenberg_marquardt(residual, [0.1, 5.0, 0.0], max_iter=2).converged



@pytest.mark.parametrize("fallback", [False, True])
def test_solve_small_matches_numpy_solve(fallback, monkeypatch):
    """least_squares.solve_small: np.linalg.solve's result (to 1e-13) for one system, stacks,
    and matrix right-hand sides; NaN for a singular system (only that one, in a stack); also
    through its fallback (plain np.linalg, for a numpy without the gufuncs). eigh_small:
    np.linalg.eigh's result."""
    if fallback:
        monkeypatch.setattr(least_squares, "USE_GUFUNCS", False)
    rng = np.random.default_rng(32)
    m = rng.normal(size=(4, 4))
    evals, evecs = least_squares.eigh_small(m + m.T)
    ref_vals, ref_vecs = np.linalg.eigh(m + m.T)
    np.testing.assert_allclose(evals, ref_vals, rtol=1e-13)
    np.testing.assert_allclose(np.abs(evecs.T @ ref_vecs), np.eye(4), atol=1e-12)
    a = rng.normal(size=(4, 5, 5))
    b = rng.normal(size=(4, 5, 3))
    np.testing.assert_allclose(solve_small(a[0], b[0, :, 0]),
                               np.linalg.solve(a[0], b[0, :, 0]), rtol=1e-13)
    np.testing.assert_allclose(solve_small(a, b), np.linalg.solve(a, b), rtol=1e-13)
    a[2] = 0.0
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(solve_small(np.zeros((3, 3)), np.ones(3))))
        x = solve_small(a, b)
        assert x.shape == b.shape and np.all(np.isnan(x[2]))
        if not fallback:  # np.linalg.solve fails the whole stack
            assert np.all(np.isfinite(x[[0, 1, 3]]))



@pytest.mark.parametrize("blocked", ["import", "attribute"])
def test_least_squares_without_numpy_gufuncs(blocked, monkeypatch):
    """A numpy lacking numpy.linalg._umath_linalg (ImportError) or one of its gufuncs
    (AttributeError/ImportError) still imports least_squares, which then falls back to
    np.linalg: the same solve and eigh results (to 1e-13), NaN for a singular system."""
    import importlib.util
    import sys
    import types

    if blocked == "import":
        monkeypatch.setitem(sys.modules, "numpy.linalg._umath_linalg", None)
    else:
        monkeypatch.setitem(sys.modules, "numpy.linalg._umath_linalg",
                            types.ModuleType("numpy.linalg._umath_linalg"))
    # a fresh copy of the module, so the one every other test uses is left alone
    spec = importlib.util.spec_from_file_location("_least_squares_fallback",
                                                  least_squares.__file__)
    ls = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ls)
    assert ls.USE_GUFUNCS is False
    rng = np.random.default_rng(37)
    a, b = rng.normal(size=(3, 4, 4)), rng.normal(size=(3, 4, 2))
    np.testing.assert_allclose(ls.solve_small(a, b), np.linalg.solve(a, b), rtol=1e-13)
    np.testing.assert_allclose(ls.solve_small(a[0], b[0, :, 0]),
                               np.linalg.solve(a[0], b[0, :, 0]), rtol=1e-13)
    m = a[0] + a[0].T
    np.testing.assert_allclose(ls.eigh_small(m)[0], np.linalg.eigh(m)[0], rtol=1e-13)
    with np.errstate(invalid="ignore"):
        assert np.all(np.isnan(ls.solve_small(np.zeros((3, 3)), np.ones(3))))
