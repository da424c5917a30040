"""Figures of a flight and of estimates against truth, after the paper's Figs. 6 and 8-14.

Every function takes tables (dicts of 1-D arrays, SI units and radians, as in the log files),
writes one PNG and returns its path. Angles and rates are shown in degrees. Matplotlib's Agg
backend is used through :class:`matplotlib.figure.Figure`, so no display and no global pyplot
state are involved.
"""
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from vgraph.datasets.city import is_ground_point

#: Line styles of the methods, the paper's where it has one (J1 dashed magenta, J2 dotted blue,
#: J3 dash-dot red); other names cycle through the rest.
METHOD_STYLES = {
    "J1": dict(color="m", linestyle="--"),
    "J2": dict(color="tab:blue", linestyle=":"),
    "J3": dict(color="tab:red", linestyle="-."),
}
_MORE_STYLES = [dict(color="tab:green", linestyle="--"), dict(color="tab:orange", linestyle="-."),
                dict(color="tab:cyan", linestyle=":"), dict(color="tab:brown", linestyle="--"),
                dict(color="tab:olive", linestyle="-.")]
_TRUTH_STYLE = dict(color="k", linestyle="-", linewidth=1.6)

#: (column, axis label, scale to display units) of the quantities the figures know.
QUANTITIES = {
    "p_rad_s": ("p, deg/s", np.rad2deg(1.0)),
    "q_rad_s": ("q, deg/s", np.rad2deg(1.0)),
    "r_rad_s": ("r, deg/s", np.rad2deg(1.0)),
    "alpha_rad": ("alpha, deg", np.rad2deg(1.0)),
    "beta_rad": ("beta, deg", np.rad2deg(1.0)),
    "phi_rad": ("phi, deg", np.rad2deg(1.0)),
    "theta_rad": ("theta, deg", np.rad2deg(1.0)),
    "psi_rad": ("psi, deg", np.rad2deg(1.0)),
    "airspeed_m_s": ("airspeed, m/s", 1.0),
}


def _column(table, name, where):
    if name not in table:
        raise ValueError(f"{where} lacks the column {name!r} (has {', '.join(sorted(table))})")
    return np.asarray(table[name], dtype=float).ravel()


def _save(fig, path):
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path


def _method_style(name, i):
    return METHOD_STYLES.get(name, _MORE_STYLES[i % len(_MORE_STYLES)])


def _time_series(truth, columns, path, title, estimates=None, sigma=True, n_sigma=3.0):
    """One panel per column: truth in black, each method overlaid, optional sigma bands."""
    estimates = dict(estimates or {})
    n = len(columns)
    fig = Figure(figsize=(8.5, 2.2 * n + 0.8), layout="constrained")
    axes = fig.subplots(n, 1, sharex=True, squeeze=False)[:, 0]
    t_truth = _column(truth, "t_s", "truth") if truth is not None else None
    for ax, col in zip(axes, columns):
        label, scale = QUANTITIES.get(col, (col, 1.0))
        for i, (name, est) in enumerate(estimates.items()):
            t = _column(est, "t_s", f"estimates {name!r}")
            y = _column(est, col, f"estimates {name!r}") * scale
            style = _method_style(name, i)
            sig_col = f"sigma_{col}"
            banded = sigma is True or (not isinstance(sigma, bool) and name in sigma)
            if banded and sig_col in est:
                s = np.asarray(est[sig_col], dtype=float) * scale * n_sigma
                if np.any(np.isfinite(s)):
                    ax.fill_between(t, y - s, y + s, color=style["color"], alpha=0.15,
                                    linewidth=0, label=f"{name} ±{n_sigma:g}σ")
            ax.plot(t, y, linewidth=1.2, label=name, **style)
        if truth is not None:
            y_truth = _column(truth, col, "truth") * scale
            ax.plot(t_truth, y_truth, label="truth", **_TRUTH_STYLE)
            limit_to_truth(ax, y_truth, estimates, col, scale)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time, s")
    handles, labels = axes[0].get_legend_handles_labels()
    if len(labels) > 1:
        axes[0].legend(handles, labels, loc="best", fontsize="small", ncol=min(len(labels), 4))
    if title:
        fig.suptitle(title)
    return _save(fig, path)


def limit_to_truth(ax, y_truth, estimates, col, scale, floor=3.0):
    """Keep a panel's y axis on the truth's range and name the methods that leave it.

    The range is padded by 15 % of its span, at least ``floor`` display units, so a method's
    wild frames do not flatten everyone else's.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    y_truth : array, shape (M,)
        The truth, display units.
    estimates : dict
        Method name -> estimates table (SI units).
    col : str
        The column shown.
    scale : float
        SI to display units.
    floor : float
        Least padding, display units.
    """
    lo, hi = np.nanmin(y_truth), np.nanmax(y_truth)
    pad = max(0.15 * (hi - lo), floor)
    lo, hi = lo - pad, hi + pad
    outside = [name for name, est in estimates.items()
               if np.any((np.asarray(est[col], dtype=float) * scale < lo)
                         | (np.asarray(est[col], dtype=float) * scale > hi))]
    ax.set_ylim(lo, hi)
    if outside:
        ax.text(0.995, 0.02, "beyond the axes: " + ", ".join(outside), transform=ax.transAxes,
                ha="right", va="bottom", fontsize="x-small", color="0.35")


def plot_attitude_and_rates(truth, path, title="Attitude and body rates"):
    """Euler angles and body rates against time (paper Figs. 8-9).

    Parameters
    ----------
    truth : table
        ``t_s``, ``phi_rad, theta_rad, psi_rad`` (rad), ``p_rad_s, q_rad_s, r_rad_s`` (rad/s).
    path : str or Path
        PNG to write.

    Returns
    -------
    Path
    """
    t = _column(truth, "t_s", "truth")
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(3, 2, sharex=True)
    for row, (angle, rate) in enumerate((("phi_rad", "p_rad_s"), ("theta_rad", "q_rad_s"),
                                         ("psi_rad", "r_rad_s"))):
        for ax, col in ((axes[row, 0], angle), (axes[row, 1], rate)):
            label, scale = QUANTITIES[col]
            ax.plot(t, _column(truth, col, "truth") * scale, **_TRUTH_STYLE)
            ax.set_ylabel(label)
            ax.grid(True, alpha=0.3)
    axes[0, 0].set_title("attitude (Euler 3-2-1, roll unwrapped)")
    axes[0, 1].set_title("body rates")
    for ax in axes[-1]:
        ax.set_xlabel("time, s")
    fig.suptitle(title)
    return _save(fig, path)


def plot_air_data(truth, path, title="Airspeed and wind-axis angles"):
    """Airspeed, angle of attack and sideslip against time (paper Fig. 10).

    Parameters
    ----------
    truth : table
        ``t_s``, ``airspeed_m_s`` (m/s), ``alpha_rad``, ``beta_rad`` (rad).
    path : str or Path

    Returns
    -------
    Path
    """
    return _time_series(truth, ("airspeed_m_s", "alpha_rad", "beta_rad"), path, title)


def plot_rate_estimates(truth, estimates, path, sigma=True, title="Body-rate estimates"):
    """Estimated body rates of several methods over truth (paper Figs. 11 and 13).

    Parameters
    ----------
    truth : table or None
        ``t_s, p_rad_s, q_rad_s, r_rad_s``.
    estimates : dict of str -> table
        Method name (``J1``, ``J2``, ``J3`` get the paper's line styles) to its estimates
        (``t_s`` and the rate columns; optional ``sigma_p_rad_s``... for the band).
    path : str or Path
    sigma : bool or collection of str
        Draw a 3-sigma band where the ``sigma_*`` columns are finite: for every method
        (True), none (False) or the methods named.

    Returns
    -------
    Path
    """
    return _time_series(truth, ("p_rad_s", "q_rad_s", "r_rad_s"), path, title,
                        estimates=estimates, sigma=sigma)


def plot_wind_angle_estimates(truth, estimates, path, sigma=True,
                              title="Angle-of-attack and sideslip estimates"):
    """Estimated alpha and beta of several methods over truth (paper Figs. 12 and 14).

    Parameters as :func:`plot_rate_estimates`, with ``alpha_rad, beta_rad`` columns.

    Returns
    -------
    Path
    """
    return _time_series(truth, ("alpha_rad", "beta_rad"), path, title, estimates=estimates,
                        sigma=sigma)


def plot_trajectory(truth, city, path, title="Trajectory through the city", label_every_s=2.0):
    """The flight path through the city, top and side views (paper Fig. 6).

    Parameters
    ----------
    truth : table
        ``t_s, north_m, east_m, down_m`` (NED, m, ground at ``down = 0``).
    city : vgraph.datasets.city.City or None
        Its ``boxes`` are drawn (footprints shaded by height; heights in the side view) and its
        ground points shown faintly in the top view.
    path : str or Path
    label_every_s : float
        Time marks along the path, s.

    Returns
    -------
    Path
    """
    t = _column(truth, "t_s", "truth")
    north, east = _column(truth, "north_m", "truth"), _column(truth, "east_m", "truth")
    h = -_column(truth, "down_m", "truth")
    boxes = np.zeros((0, 5)) if city is None else np.asarray(city.boxes, dtype=float)
    fig = Figure(figsize=(12, 6.5), layout="constrained")
    top, side = fig.subplots(1, 2, width_ratios=[1.0, 1.4])
    # Top view: east to the right, north up.
    hmax = max(boxes[:, 4].max(), 1.0) if len(boxes) else 1.0
    from matplotlib import colormaps
    cmap = colormaps["Greys"]
    for b in boxes:
        top.add_patch(Rectangle((b[1], b[0]), b[3] - b[1], b[2] - b[0], linewidth=0.3,
                                edgecolor="0.3", facecolor=cmap(0.25 + 0.6 * b[4] / hmax)))
    if city is not None:
        pts = np.asarray(city.points)
        ground = is_ground_point(pts, city.point_face)
        top.plot(pts[ground, 1], pts[ground, 0], ".", color="tab:green", markersize=1.0,
                 alpha=0.4, label="ground features")
    top.plot(east, north, color="tab:red", linewidth=2.0, label="flight path")
    marks = _time_marks(t, label_every_s)
    top.plot(east[marks], north[marks], "o", color="tab:red", markersize=3)
    for k in marks:
        top.annotate(f"{t[k]:g} s", (east[k], north[k]), textcoords="offset points",
                     xytext=(5, -3), fontsize=7, color="tab:red")
    span_n = np.ptp(north) + 1200.0
    span_e = np.ptp(east) + 1200.0
    cn, ce = 0.5 * (north.max() + north.min()), 0.5 * (east.max() + east.min())
    half = 0.5 * max(span_n, span_e)
    top.set_xlim(ce - half, ce + half)
    top.set_ylim(cn - half, cn + half)
    top.set_aspect("equal")
    top.set_xlabel("east, m")
    top.set_ylabel("north, m")
    top.set_title("top view (buildings darker = taller)")
    top.legend(loc="lower right", fontsize="small")
    # Side view: distance along the ground track against height; buildings within the corridor
    # drawn at their position along the track.
    along = np.r_[0.0, np.cumsum(np.hypot(np.diff(north), np.diff(east)))]
    if len(boxes):
        c = np.column_stack([0.5 * (boxes[:, 0] + boxes[:, 2]), 0.5 * (boxes[:, 1] + boxes[:, 3])])
        d2 = (c[:, None, 0] - north[None]) ** 2 + (c[:, None, 1] - east[None]) ** 2
        nearest = np.argmin(d2, axis=1)
        lateral = np.sqrt(d2[np.arange(len(c)), nearest])
        width = np.maximum(boxes[:, 2] - boxes[:, 0], boxes[:, 3] - boxes[:, 1])
        for b, k, lat, w in zip(boxes, nearest, lateral, width):
            shade = 0.35 + 0.5 * min(lat / 400.0, 1.0)  # nearer the track: darker
            side.add_patch(Rectangle((along[k] - 0.5 * w, 0.0), w, b[4], linewidth=0.2,
                                     edgecolor="0.3", facecolor=str(shade), alpha=0.8))
    side.plot(along, h, color="tab:red", linewidth=2.0)
    side.plot(along[marks], h[marks], "o", color="tab:red", markersize=3)
    for k in marks:
        side.annotate(f"{t[k]:g} s", (along[k], h[k]), textcoords="offset points",
                      xytext=(3, 5), fontsize=7, color="tab:red")
    side.axhline(0.0, color="tab:green", linewidth=1.0)
    side.set_xlim(-200.0, along[-1] + 300.0)
    side.set_ylim(0.0, max(h.max(), hmax) * 1.15)
    side.set_xlabel("distance along the ground track, m")
    side.set_ylabel("height above ground, m")
    side.set_title("side view (buildings at their place along the track)")
    side.grid(True, alpha=0.3)
    fig.suptitle(title)
    return _save(fig, path)


def _time_marks(t, every):
    if every <= 0 or len(t) == 0:
        return np.zeros(0, dtype=int)
    wanted = np.arange(t[0], t[-1] + 1e-9, every)
    return np.unique(np.searchsorted(t, wanted - 1e-9).clip(0, len(t) - 1))
