"""Smoke tests of the figures: each writes a non-empty PNG from small synthetic tables."""
import numpy as np
import pytest

from vgraph.datasets.city import City, face_points
from vgraph import figures

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _truth(n=120):
    t = np.arange(n) / 30.0
    return {"t_s": t, "p_rad_s": np.sin(t), "q_rad_s": 0.2 * np.cos(t), "r_rad_s": 0.05 * t,
            "alpha_rad": 0.05 + 0.02 * np.sin(2 * t), "beta_rad": 0.01 * np.cos(t),
            "airspeed_m_s": 180.0 - 5 * t, "phi_rad": -np.pi * t / t[-1],
            "theta_rad": 0.3 * np.sin(t), "psi_rad": 0.1 * t,
            "north_m": 180.0 * t, "east_m": 5.0 * t ** 2, "down_m": -120.0 - 30.0 * t}


def _estimates(truth, scale, with_sigma):
    rng = np.random.default_rng(0)
    e = {"t_s": truth["t_s"][1:]}
    for c in ("p_rad_s", "q_rad_s", "r_rad_s", "alpha_rad", "beta_rad"):
        e[c] = truth[c][1:] + rng.normal(0.0, scale, len(e["t_s"]))
        if with_sigma:
            e["sigma_" + c] = np.full(len(e["t_s"]), scale)
    e["p_rad_s"][10:15] = np.nan  # frames without an estimate
    return e


def _city():
    boxes = np.array([[100.0, 30.0, 150.0, 70.0, 60.0], [300.0, -90.0, 340.0, -40.0, 100.0]])
    pts, face = zip(*(face_points(b, 15.24) for b in boxes))
    face = np.concatenate([f + 5 * i for i, f in enumerate(face)])
    ground = np.column_stack([np.random.default_rng(1).uniform(-500, 900, (200, 2)),
                              np.zeros(200)])
    return City(boxes=boxes, points=np.vstack(list(pts) + [ground]),
                point_face=np.concatenate([face, np.full(200, -1)]))


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 10_000


def test_trajectory_figure(tmp_path):
    out = figures.plot_trajectory(_truth(), _city(), tmp_path / "traj.png")
    assert _is_png(out)
    assert _is_png(figures.plot_trajectory(_truth(), None, tmp_path / "traj_nocity.png"))


def test_attitude_rates_and_air_data_figures(tmp_path):
    assert _is_png(figures.plot_attitude_and_rates(_truth(), tmp_path / "att.png"))
    assert _is_png(figures.plot_air_data(_truth(), tmp_path / "air.png"))


@pytest.mark.parametrize("with_sigma", [True, False])
def test_estimate_figures(tmp_path, with_sigma):
    truth = _truth()
    est = {"J1": _estimates(truth, 0.01, with_sigma), "J3": _estimates(truth, 0.003, with_sigma),
           "graph": _estimates(truth, 0.002, with_sigma)}
    assert _is_png(figures.plot_rate_estimates(truth, est, tmp_path / "sub" / "rates.png"))
    assert _is_png(figures.plot_wind_angle_estimates(truth, est, tmp_path / "wind.png"))
    assert _is_png(figures.plot_rate_estimates(None, est, tmp_path / "rates_only.png"))


def test_missing_column_is_one_clear_error(tmp_path):
    truth = _truth()
    del truth["theta_rad"]
    with pytest.raises(ValueError, match="truth lacks the column 'theta_rad'"):
        figures.plot_attitude_and_rates(truth, tmp_path / "att.png")
    est = {"J3": {"t_s": truth["t_s"], "p_rad_s": truth["p_rad_s"]}}
    with pytest.raises(ValueError, match="estimates 'J3' lacks the column 'q_rad_s'"):
        figures.plot_rate_estimates(truth, est, tmp_path / "rates.png")


def test_axes_follow_truth_and_name_methods_beyond_them(tmp_path, monkeypatch):
    from vgraph import figures
    t = np.linspace(0.0, 1.0, 11)
    truth = {"t_s": t, "alpha_rad": np.deg2rad(10 * t), "beta_rad": np.zeros(11)}
    wild = {"t_s": t, "alpha_rad": np.deg2rad(10 * t), "beta_rad": np.zeros(11)}
    wild["alpha_rad"][5] = np.deg2rad(80.0)
    seen = {}
    original = figures.limit_to_truth

    def spy(ax, *args, **kwargs):
        original(ax, *args, **kwargs)
        seen[ax.get_ylabel() or len(seen)] = (ax.get_ylim(), [x.get_text() for x in ax.texts])
    monkeypatch.setattr(figures, "limit_to_truth", spy)
    figures.plot_wind_angle_estimates(truth, {"J1": wild}, tmp_path / "w.png", sigma=())
    (alpha_lim, alpha_text), (beta_lim, beta_text) = seen.values()
    assert alpha_lim == pytest.approx((-3.0, 13.0)) and alpha_text == ["beyond the axes: J1"]
    assert beta_lim == pytest.approx((-3.0, 3.0)) and beta_text == []
