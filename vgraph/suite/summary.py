"""``summary.md``: per entry, estimator and quantity, means across seeds with 95% intervals.

Beside the errors, the Cramér-Rao bound (``crlb``, :mod:`vgraph.bounds`) and the efficiency
``RMS / CRLB`` of each seed (1: the estimator reaches the bound; below 1 only by luck, bias
towards the truth or information the bound's model lacks, e.g. the smoother's long-baseline
chords for alpha and beta).

The interval of a mean over ``n`` seeds is ``mean +- t(0.975, n - 1) s / sqrt(n)`` with ``s``
the sample standard deviation (ddof 1) and ``t`` Student's quantile: the seeds are ``n``
independent draws of the noise and outliers, and ``n`` is small (2 seeds: t = 12.7).
"""
import math
import os

import numpy as np

from vgraph.datasets.csv_tables import replace_file

#: Student's t 0.975 quantiles for 1..30 degrees of freedom.
_T975 = (12.7062047, 4.30265273, 3.18244631, 2.77644511, 2.57058184, 2.44691185, 2.36462425,
         2.30600414, 2.26215716, 2.22813885, 2.20098516, 2.17881283, 2.16036866, 2.14478669,
         2.13144955, 2.11990530, 2.10981558, 2.10092204, 2.09302405, 2.08596345, 2.07961384,
         2.07387307, 2.06865761, 2.06389856, 2.05953855, 2.05552944, 2.05183052, 2.04840714,
         2.04522964, 2.04227246)
_Z975 = 1.959963984540054
#: First line of every summary the suite writes (an older one may be replaced).
TITLE = "# vgraph suite summary"


def t_quantile_975(df):
    """Student's t 0.975 quantile for ``df`` >= 1 degrees of freedom.

    A table to 30, then the Cornish-Fisher expansion in 1/df (error < 1e-6 there).
    """
    df = int(df)
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z = _Z975
    return (z + (z ** 3 + z) / (4 * df) + (5 * z ** 5 + 16 * z ** 3 + 3 * z) / (96 * df ** 2)
            + (3 * z ** 7 + 19 * z ** 5 + 17 * z ** 3 - 15 * z) / (384 * df ** 3))


def mean_interval(values):
    """(mean, half-width of the 95% t interval, n) of the finite values (half-width NaN for
    fewer than 2)."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    n = len(v)
    if n == 0:
        return math.nan, math.nan, 0
    if n == 1:
        return float(v[0]), math.nan, 1
    return float(v.mean()), t_quantile_975(n - 1) * float(v.std(ddof=1)) / math.sqrt(n), n


def check_summary_file(path):
    """Refuse to replace a file that is not an earlier suite summary.

    Raises
    ------
    FileExistsError
    """
    if os.path.isdir(path):
        raise IsADirectoryError(f"{path}: is a directory")
    with open(path, "rb") as f:
        if not f.read(len(TITLE)) == TITLE.encode():
            raise FileExistsError(f"{path}: exists and is not a suite summary; remove it or "
                                  "choose another --out")


def _cell(mean, half, factor, digits):
    if not np.isfinite(mean):
        return "-"
    text = f"{mean * factor:.{digits}f}"
    return text + (f" ± {half * factor:.{digits}f}" if np.isfinite(half) else "")


def summarize(rows):
    """Groups of rows by (entry, estimator, quantity), in the rows' order.

    Returns
    -------
    list of dict
        ``scenario``, ``estimator``, ``quantity``, ``unit``, ``seeds`` (ok runs), ``failed``,
        and ``(mean, half-width, n)`` of ``rms``, ``bias``, ``crlb``, ``efficiency`` (each
        seed's ``rms / crlb``), ``z_rms``, ``within_3sigma``, ``frames``, ``cpu_s`` across the
        ok seeds (SI units).
    """
    groups = {}
    for row in rows:
        groups.setdefault((row["scenario"], row["estimator"], row["quantity"]), []).append(row)
    out = []
    for (scenario, estimator, quantity), members in groups.items():
        ok = [r for r in members if r["status"] == "ok"]
        entry = {"scenario": scenario, "estimator": estimator, "quantity": quantity,
                 "unit": members[0]["unit"], "seeds": len(ok),
                 "failed": len(members) - len(ok)}
        for key in ("rms", "bias", "crlb", "z_rms", "within_3sigma", "frames", "cpu_s"):
            entry[key] = mean_interval([r[key] for r in ok])
        entry["efficiency"] = mean_interval([_efficiency(r) for r in ok])
        out.append(entry)
    return out


def _efficiency(row):
    """``rms / crlb`` of a row; NaN without a positive finite bound."""
    crlb = row.get("crlb", math.nan)
    if not (np.isfinite(crlb) and crlb > 0 and np.isfinite(row["rms"])):
        return math.nan
    return row["rms"] / crlb


def format_efficiency(groups):
    """Lines of the efficiency table: per entry and estimator, ``RMS / CRLB`` of each quantity
    (mean ± 95% half-width across seeds)."""
    lines = ["## Efficiency: RMS / CRLB", "",
             "Per-frame estimators against the per-frame bound, the factor graph against its "
             "posterior bound (stage one's model: its alpha and beta lack the chords).", "",
             "| entry | estimator | p | q | r | alpha | beta |", "|---|---|---|---|---|---|---|"]
    cells = {}
    for g in groups:
        cells.setdefault((g["scenario"], g["estimator"]), {})[g["quantity"]] = g
    for (scenario, estimator), by_q in cells.items():
        values = [_cell(*by_q[q]["efficiency"][:2], 1.0, 2) if q in by_q else "-"
                  for q in ("p", "q", "r", "alpha", "beta")]
        lines.append(f"| {scenario} | {estimator} | " + " | ".join(values) + " |")
    return lines


def format_overview(groups):
    """Lines of the overview table: per entry and estimator, the RMS error of each quantity
    (mean ± 95% half-width across seeds; deg/s, deg) and the CPU seconds per run."""
    lines = ["## Overview: RMS error", "",
             "| entry | estimator | seeds | p | q | r | alpha | beta | CPU s |",
             "|---|---|---|---|---|---|---|---|---|"]
    cells = {}
    for g in groups:
        cells.setdefault((g["scenario"], g["estimator"]), {})[g["quantity"]] = g
    factor = 180.0 / math.pi
    for (scenario, estimator), by_q in cells.items():
        first = next(iter(by_q.values()))
        seeds = f"{first['seeds']}" + (f" ({first['failed']} failed)" if first["failed"] else "")
        values = [_cell(*by_q[q]["rms"][:2], factor, 3) if q in by_q else "-"
                  for q in ("p", "q", "r", "alpha", "beta")]
        cpu = _cell(first["cpu_s"][0], math.nan, 1.0, 1)
        lines.append(f"| {scenario} | {estimator} | {seeds} | " + " | ".join(values)
                     + f" | {cpu} |")
    return lines


def format_summary(rows, quick=False):
    """The Markdown text of ``summary.md`` from ``results.csv``'s rows."""
    groups = summarize(rows)
    seeds = sorted({r["seed"] for r in rows})
    lines = [TITLE, "",
             f"{'Quick suite' if quick else 'Suite'}: {len({g['scenario'] for g in groups})} "
             f"entries, seeds {', '.join(map(str, seeds))}. Each cell is the mean across the "
             "seeds that ran ± the half-width of its 95% confidence interval (Student's t with "
             "n - 1 degrees of freedom: t = 12.7 for 2 seeds, 4.30 for 3); rates in deg/s, "
             "angles in deg. `z_rms`: RMS of error / the estimate's sigma (1 when the sigmas "
             "are honest); `in 3σ`: share of frames within 3 sigma; `frames`: frames giving "
             "the quantity, and CPU, the estimator's seconds per run, are means. `CRLB`: the "
             "RMS over those frames of the Cramér-Rao bound's sigma (Gaussian noise of the "
             "entry's pixel-noise variance, flow and position noise; outlier tracks counted "
             "as good ones), `eff`: RMS / CRLB per seed.",
             ""]
    by_scenario = {}
    for g in groups:
        by_scenario.setdefault(g["scenario"], []).append(g)
    lines += format_overview(groups) + [""] + format_efficiency(groups) + [""]
    for scenario, members in by_scenario.items():
        lines += [f"## {scenario}", "",
                  "| estimator | quantity | seeds | RMS | CRLB | eff | bias | z_rms | in 3σ % | "
                  "frames | CPU s |", "|---|---|---|---|---|---|---|---|---|---|---|"]
        for g in members:
            factor = 180.0 / math.pi
            seeds_text = f"{g['seeds']}" + (f" ({g['failed']} failed)" if g["failed"] else "")
            lines.append(
                f"| {g['estimator']} | {g['quantity']} | {seeds_text} | "
                f"{_cell(*g['rms'][:2], factor, 3)} | {_cell(*g['crlb'][:2], factor, 3)} | "
                f"{_cell(*g['efficiency'][:2], 1.0, 2)} | {_cell(*g['bias'][:2], factor, 3)} | "
                f"{_cell(*g['z_rms'][:2], 1.0, 2)} | "
                f"{_cell(*g['within_3sigma'][:2], 100.0, 0)} | "
                f"{_cell(g['frames'][0], math.nan, 1.0, 0)} | "
                f"{_cell(g['cpu_s'][0], math.nan, 1.0, 1)} |")
        lines.append("")
    failures = sorted({(r["scenario"], r["seed"], r["estimator"], r["status"]) for r in rows
                       if r["status"] != "ok"})
    if failures:
        lines += ["## Failed runs", ""]
        lines += [f"- {s} seed {seed} {est}: {status}" for s, seed, est, status in failures]
        lines.append("")
    return "\n".join(lines)


def write_summary(path, rows, quick=False):
    """Write :func:`format_summary` atomically to ``path``."""
    replace_file(path, format_summary(rows, quick=quick))
