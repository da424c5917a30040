"""``vgraph demo``: the paper's Section V on the built-in ``paper`` scenario.

Simulates the F-16 flight noise-free and with 0.5 px of uniform pixel noise, runs the paper's
per-frame J1, J2, J3 and the J3 factor graph (the offline smoother with its long-baseline
chords, the same without them, and the causal fixed-lag smoother), prints Tables 1-3 beside the
paper's numbers and writes the figures (Figs. 6, 8-14). The paper's noisy Table 2 rests on one
noise draw; the demo then repeats the noisy case over many seeds (:func:`monte_carlo`, through
the scenario suite's runner and Dask) and prints each estimator's RMS as a mean with its 95%
confidence interval beside the Cramér-Rao bound.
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
#: Estimators of the Monte Carlo table (suite names, :func:`vgraph.suite.runner.estimator_names`)
#: and their labels in the demo's tables.
MONTE_CARLO_ESTIMATORS = (("j1", "J1"), ("j2", "J2"), ("j3", "J3"),
                          ("smoother", "J3 smoother"), ("fixed-lag", "J3 fixed-lag"))
#: Noise seeds of the Monte Carlo table by default: enough for a 95% interval of about
#: +-0.47 standard deviations of a seed's RMS (t(0.975, 19) / sqrt(20)).
MONTE_CARLO_SEEDS = 20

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


def monte_carlo(out_dir, scenario="paper", noise_px=0.5, seeds=MONTE_CARLO_SEEDS,
                dispatch=None, workers=None, progress=True):
    """The noisy case over ``seeds`` noise draws: every Monte Carlo estimator on each.

    Runs through :func:`vgraph.suite.runner.run_suite` (a Dask ``LocalCluster`` by default), so
    ``out_dir`` gets its ``results.csv`` and ``summary.md``, and a second call skips the runs
    already there. Seed ``s`` draws the noise of run ``s``; the flight is the scenario's.

    Parameters
    ----------
    out_dir : path
    scenario : str
        Shipped scenario name or YAML path.
    noise_px : float
        Half-width of the uniform pixel noise, px.
    seeds : int
        Noise draws, seeds ``0 .. seeds - 1``.
    dispatch, workers
        As :func:`vgraph.suite.runner.run_suite` (``"serial"``: in this process).
    progress : bool

    Returns
    -------
    list of dict
        The rows of ``results.csv`` (SI units).
    """
    from vgraph.datasets.scenario import load_scenario
    from vgraph.suite.entries import entry_from_dict
    from vgraph.suite.runner import run_suite

    duration = load_scenario(scenario).duration_s
    base = str(scenario) if not Path(str(scenario)).suffix else str(Path(scenario).resolve())
    entry = entry_from_dict({
        "name": f"demo-{Path(str(scenario)).stem}", "base": base,
        "summary": f"vgraph demo's noisy case: {noise_px} px uniform noise",
        "duration_s": duration, "noise": {"px": float(noise_px), "kind": "uniform"}},
        source=f"<vgraph demo: {scenario}>")
    rows, _ = run_suite([entry], range(int(seeds)), [n for n, _ in MONTE_CARLO_ESTIMATORS],
                        out_dir, dispatch=dispatch, workers=workers, progress=progress)
    return rows


def format_monte_carlo_table(rows, title=""):
    """Table 2 over seeds: per estimator, the RMS error (mean +- 95% half-width across seeds),
    its Cramér-Rao bound, the efficiency RMS / CRLB and the share of errors within 3 sigma.

    Parameters
    ----------
    rows : list of dict
        :func:`monte_carlo`'s rows.
    title : str
    """
    from vgraph.suite.summary import summarize

    groups = {(g["estimator"], g["quantity"]): g for g in summarize(rows)}
    labels = [(name, label) for name, label in MONTE_CARLO_ESTIMATORS
              if (name, "p") in groups]
    seeds = max((groups[(n, "p")]["seeds"] for n, _ in labels), default=0)
    deg = 180.0 / np.pi

    def cells(name, key, factor, digits, width):
        out = []
        for q in QUANTITIES:
            mean, half, _ = groups[(name, q)][key]
            text = "-" if not np.isfinite(mean) else f"{mean * factor:.{digits}f}" + (
                f"±{half * factor:.{digits}f}" if np.isfinite(half) else "")
            out.append(f"{text:>{width}s}")
        return "".join(out)

    lines = [title, f"RMS error over {seeds} noise seeds, mean ± 95% interval (p, q, r in deg/s; "
             "alpha, beta in deg)",
             f"{'method':14s}" + "".join(f"{q:>16s}" for q in QUANTITIES) + "   failed runs"]
    for name, label in labels:
        failed = groups[(name, "p")]["failed"]
        lines.append(f"{label:14s}" + cells(name, "rms", deg, 3, 16) + f"   {failed:>11d}")
    lines.append("Cramér-Rao bound (RMS of its sigma over the frames scored): per frame for "
                 "J1-J3, the graph's posterior bound for the smoothers")
    for name, label in labels:
        lines.append(f"{label:14s}" + cells(name, "crlb", deg, 3, 16))
    lines.append("efficiency RMS / CRLB | share of errors within 3 sigma, %")
    for name, label in labels:
        lines.append(f"{label:14s}" + cells(name, "efficiency", 1.0, 2, 11) + "   |"
                     + cells(name, "within_3sigma", 100.0, 0, 8))
    return "\n".join(lines)


def run_demo(out_dir="demo_out", progress=True, scenario="paper", noise_px=0.5, seed=0,
             seeds=MONTE_CARLO_SEEDS, dispatch=None, workers=None):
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
    seeds : int
        Noise draws of the Monte Carlo table (:func:`monte_carlo`, into ``out_dir/monte_carlo``);
        0 skips it.
    dispatch, workers
        Of the Monte Carlo runs, as :func:`vgraph.suite.runner.run_suite`.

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
    print(text, flush=True)
    (out / "tables.txt").write_text(text + "\n")
    if seeds:
        _say(f"Monte Carlo: the noisy case over {seeds} noise seeds", progress)
        rows = monte_carlo(out / "monte_carlo", scenario, noise_px, seeds, dispatch=dispatch,
                           workers=workers, progress=progress)
        mc = format_monte_carlo_table(
            rows, f"Table 2 over {seeds} seeds: {noise_px} px uniform pixel noise")
        print("\n" + mc)
        text += "\n\n" + mc
        (out / "tables.txt").write_text(text + "\n")
    _say("writing figures", progress)
    for path in write_figures(out, cases, city):
        print(f"wrote {path}")
    return cases
