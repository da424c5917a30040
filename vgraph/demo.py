"""``vgraph demo``: the paper's Section V on the built-in ``paper`` scenario.

Simulates the F-16 flight noise-free and with 0.5 px of uniform pixel noise, runs the paper's
per-frame J1, J2, J3 and the J3 factor graph (the offline smoother with its long-baseline
chords, the same without them, and the causal fixed-lag smoother), prints Tables 1-3 beside the paper's numbers and writes the figures (Figs. 6, 8-14).
"""
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from vgraph.evaluate import QUANTITIES as EVALUATED
from vgraph.evaluate import evaluate
from vgraph.pipeline import run_estimators

#: (label, method, mode[, options]) of every estimator the demo runs.
ESTIMATORS = (("J1", "j1", "frame"), ("J2", "j2", "frame"), ("J3", "j3", "frame"),
              ("J3 smoother", "j3", "smoother"),
              ("J3 no chords", "j3", "smoother", {"chord_lag_s": 0.0}),
              ("J3 fixed-lag", "j3", "fixed-lag"))

QUANTITIES = tuple(EVALUATED)     # p, q, r, alpha, beta

#: The paper's Tables 1 and 2: 2-norm of total error, rates in rad/s, angles in deg.
PAPER_TWO_NORM = {
    "noise-free": {"J1": (0.0245, 0.0219, 0.0449, 0.2538, 0.3503),
                   "J2": (0.2113, 0.3002, 0.4146, 5.2542, 5.7387),
                   "J3": (0.0059, 0.0089, 0.0056, 0.1036, 0.0552)},
    "noisy": {"J1": (0.2789, 0.4200, 0.3963, 14.6860, 12.5938),
              "J2": (0.4323, 0.6296, 0.7359, 10.8991, 13.2984),
              "J3": (0.3495, 0.5204, 0.5996, 13.2852, 12.3931)},
}
#: The paper's Table 3: MATLAB CPU seconds for the 20 s manoeuvre (noise-free, noisy).
PAPER_CPU_S = {"J1": (9383.7, 9492.5), "J2": (1678.3, 1995.1), "J3": (680.3, 791.4)}


@dataclass
class CaseResult:
    """One simulated log and every estimator's results on it."""

    name: str
    log: object
    estimates: dict = field(default_factory=dict)   # label -> estimates table
    errors: dict = field(default_factory=dict)      # label -> evaluate() result
    seconds: dict = field(default_factory=dict)     # label -> seconds by run_case's clock


def _say(message, progress):
    if progress:
        print(message, file=sys.stderr, flush=True)


def run_case(name, log, progress=False, estimators=ESTIMATORS, clock=time.process_time):
    """Run every estimator on one log and evaluate it; each is timed by ``clock`` (CPU time by
    default), flow from tracks excluded (:func:`vgraph.pipeline.run_estimators`)."""
    case = CaseResult(name, log)
    for label, run in run_estimators(log, estimators, progress, clock, name=name).items():
        case.seconds[label] = run.seconds
        case.estimates[label] = run.estimates
        case.errors[label] = evaluate(run.estimates, log.truth)
    return case


def _display_two_norm(err, q):
    """The paper's units: rates in rad/s, angles in degrees."""
    value = err[q]["norm2"]
    return value if q in ("p", "q", "r") else np.rad2deg(value)


def format_error_table(case, paper=None, title=""):
    """Table 1/2 in the paper's form (2-norm: rad/s and deg), ours beside the paper's, then RMS."""
    lines = [title, "2-norm of total error (p, q, r in rad/s; alpha, beta in deg)",
             f"{'method':14s}" + "".join(f"{q:>9s}" for q in QUANTITIES)
             + ("   | paper:" + "".join(f"{q:>9s}" for q in QUANTITIES) if paper else "")]
    for label, err in case.errors.items():
        row = f"{label:14s}" + "".join(f"{_display_two_norm(err, q):9.4f}" for q in QUANTITIES)
        if paper:
            ref = paper.get(label)
            row += "   |       " + ("".join(f"{v:9.4f}" for v in ref) if ref
                                    else "".join(f"{'-':>9s}" for _ in QUANTITIES))
        lines.append(row)
    lines.append("RMS error (p, q, r in deg/s; alpha, beta in deg)")
    lines.append(f"{'method':14s}" + "".join(f"{q:>9s}" for q in QUANTITIES)
                 + "   frames: rates  angles")
    for label, err in case.errors.items():
        lines.append(f"{label:14s}" + "".join(f"{np.rad2deg(err[q]['rms']):9.3f}"
                                              for q in QUANTITIES)
                     + f"   {err['p']['n_used']:>13d} {err['alpha']['n_used']:>7d}")
    return "\n".join(lines)


def format_cpu_table(cases, flight_s):
    """Table 3's counterpart: CPU seconds per method and the ratio to real time."""
    names = [c.name for c in cases]
    head = f"{'method':14s}" + "".join(f"{n + ' CPU s':>22s}" for n in names) \
        + "".join(f"{n + ' x real time':>26s}" for n in names) + "   paper MATLAB CPU s"
    lines = [f"CPU time for the {flight_s:.1f} s flight (this machine, one process)", head]
    for label in cases[0].seconds:
        paper = PAPER_CPU_S.get(label)
        lines.append(f"{label:14s}" + "".join(f"{c.seconds[label]:22.2f}" for c in cases)
                     + "".join(f"{c.seconds[label] / flight_s:26.3f}" for c in cases)
                     + (f"   {paper[0]:.1f} / {paper[1]:.1f}" if paper else "   -"))
    return "\n".join(lines)


def write_figures(out_dir, cases, city):
    """Figures 6 and 8-14 of the paper, from the demo's logs and estimates."""
    from vgraph import figures

    out = Path(out_dir)
    truth = cases[0].log.truth
    paths = [figures.plot_trajectory(truth, city, out / "fig06_trajectory.png"),
             figures.plot_attitude_and_rates(truth, out / "fig08_09_attitude_rates.png"),
             figures.plot_air_data(truth, out / "fig10_airspeed_alpha_beta.png")]
    for case, (rate_fig, wind_fig) in zip(cases, (("fig11", "fig12"), ("fig13", "fig14"))):
        # Per-frame methods as in the paper, plus the smoother with its 3-sigma band.
        shown = {k: v for k, v in case.estimates.items()
                 if k in ("J1", "J2", "J3", "J3 no chords", "J3 smoother")}
        band = ("J3 smoother",)
        paths.append(figures.plot_rate_estimates(
            case.log.truth, shown, out / f"{rate_fig}_rates_{case.name}.png", sigma=band,
            title=f"Body-rate estimates, {case.name}"))
        paths.append(figures.plot_wind_angle_estimates(
            case.log.truth, shown, out / f"{wind_fig}_wind_angles_{case.name}.png", sigma=band,
            title=f"Angle-of-attack and sideslip estimates, {case.name}"))
    return paths


def run_demo(out_dir="demo_out", progress=True, scenario="paper", noise_px=0.5, seed=0):
    """Simulate, estimate, evaluate; print the tables and write logs, estimates and figures.

    Parameters
    ----------
    out_dir : path
        Receives ``<case>/`` logs with one ``estimates_<method>.csv`` per estimator, the
        figures and ``tables.txt``.
    progress : bool
        Stage messages and progress bars on stderr.
    scenario : str
        Shipped scenario name or YAML path.
    noise_px : float
        Half-width of the uniform pixel noise of the noisy case, px.
    seed : int
        Seed of the pixel noise.

    Returns
    -------
    list of CaseResult
        The noise-free and the noisy case.
    """
    from vgraph.datasets.flightlog import write_estimates, write_log
    from vgraph.datasets.simulate import simulate_logs

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _say(f"simulating '{scenario}' (noise-free and {noise_px} px uniform noise)", progress)
    city, logs = simulate_logs(scenario, (0.0, noise_px), noise="uniform", seed=seed)
    cases = []
    for name, log in zip(("noise-free", "noisy"), logs):
        case_dir = out / name
        write_log(case_dir, log.camera, log.tracks, log.truth)
        case = run_case(name, log, progress=progress)
        for label, table in case.estimates.items():
            write_estimates(case_dir / f"estimates_{label.lower().replace(' ', '_')}.csv", table)
        cases.append(case)
    t = cases[0].log.truth["t_s"]
    text = "\n\n".join([
        format_error_table(cases[0], PAPER_TWO_NORM["noise-free"],
                           "Table 1: noise-free"),
        format_error_table(cases[1], PAPER_TWO_NORM["noisy"],
                           f"Table 2: {noise_px} px uniform pixel noise"),
        format_cpu_table(cases, float(t[-1] - t[0]))])
    print(text)
    (out / "tables.txt").write_text(text + "\n")
    _say("writing figures", progress)
    for path in write_figures(out, cases, city):
        print(f"wrote {path}")
    return cases
