"""Running the suite: estimators x entries x seeds, through Dask, into ``results.csv``.

One *run* is one estimator on one seed of one entry: :func:`run_task` builds the log
(:func:`vgraph.suite.logs.build_log`), runs the estimator (:func:`vgraph.compare.compare`:
vgraph's estimators and the OpenCV five-point peer; the per-frame MLE through
:func:`vgraph.pipeline.run_estimators`; timed in CPU seconds of the worker's thread, flow from
tracks excluded) and scores it (:func:`vgraph.evaluate.evaluate`) beside its Cramér-Rao bound
(``crlb``: the RMS over the frames scored of the per-frame bound for per-frame estimators,
of the graph's posterior bound for the factor-graph modes, :func:`vgraph.suite.logs.run_bounds`),
and returns one row per quantity. The same function runs in-process (``dispatch="serial"``) or on
Dask workers: a :class:`distributed.LocalCluster` of processes by default, or any
:class:`distributed.Client` (``--scheduler tcp://HOST:PORT``), submitted the same way.

Only the driver writes: after every finished run the whole ``results.csv`` is rewritten
through a temporary file and renamed (:func:`vgraph.datasets.csv_tables.replace_file`), so a
kill leaves the file of the runs finished so far, never half a row. A later call with the
same ``out_dir`` skips the runs whose rows are there with status ``ok`` and runs again those
that failed. A run that raises records ``error: Type: message`` in its rows' ``status``.
"""
import csv
import io
import math
import os
import sys
import time
import traceback

import numpy as np

from vgraph.datasets.csv_tables import LogFormatError, read_text, replace_file

#: Columns of ``results.csv``. ``rms``, ``bias`` (mean error), ``std``, ``crlb`` are in the
#: row's ``unit`` (SI: rad/s for p, q, r, rad for alpha, beta); ``z_rms`` (RMS of error/sigma)
#: and ``within_3sigma`` (a fraction) are unitless; ``frames`` counts the frames giving the
#: quantity, ``frames_total`` the log's; ``cpu_s`` is the estimator's CPU time, s; ``log_s``
#: the log's length, s; ``definition`` the entry's content hash. ``crlb``: the RMS of the
#: bound's sigma over the frames that give the quantity (empty where no frame has a finite
#: bound).
COLUMNS = ("scenario", "seed", "estimator", "quantity", "unit", "rms", "bias", "std", "crlb",
           "z_rms", "within_3sigma", "frames", "frames_total", "cpu_s", "log_s", "definition",
           "status")
_FLOATS = ("rms", "bias", "std", "crlb", "z_rms", "within_3sigma", "cpu_s", "log_s")
_INTS = ("seed", "frames", "frames_total")
QUANTITY_NAMES = ("p", "q", "r", "alpha", "beta")
UNITS = {"p": "rad/s", "q": "rad/s", "r": "rad/s", "alpha": "rad", "beta": "rad"}
RESULTS_FILE = "results.csv"
SUMMARY_FILE = "summary.md"


#: The per-frame baseline ``--quick`` runs beside ``vgraph compare``'s defaults.
QUICK_EXTRA = ("mle",)
#: The estimators scored against the graph's posterior bound (the others: per frame).
GRAPH_ESTIMATORS = ("smoother", "isam2", "fixed-lag")


def estimator_names():
    """Every estimator the suite can run (:data:`vgraph.compare.METHOD_NAMES`: vgraph's, the
    MLE and the OpenCV peers), in order."""
    from vgraph.compare import METHOD_NAMES

    return tuple(METHOD_NAMES)


def default_estimators(quick=False):
    """Default estimators: every one but the peer's LMEDS variant; under ``quick`` those of
    ``vgraph compare`` (J1 and iSAM2, the slowest, left out) and the MLE, the per-frame
    baseline."""
    from vgraph.compare import DEFAULT_METHODS

    if quick:
        return tuple(DEFAULT_METHODS) + tuple(m for m in QUICK_EXTRA if m not in DEFAULT_METHODS)
    return tuple(m for m in estimator_names() if m != "five-point-lmeds")


class Task:
    """One run: an entry, a seed, an estimator and the log's length (picklable)."""

    __slots__ = ("entry", "seed", "estimator", "duration_s")

    def __init__(self, entry, seed, estimator, duration_s):
        self.entry, self.seed, self.estimator = entry, int(seed), estimator
        self.duration_s = float(duration_s)

    @property
    def key(self):
        return (self.entry.name, self.seed, self.estimator)

    def __getstate__(self):
        return (self.entry, self.seed, self.estimator, self.duration_s)

    def __setstate__(self, state):
        self.entry, self.seed, self.estimator, self.duration_s = state


def _clean_message(text):
    """One line without CSV's special characters (results.csv holds plain words)."""
    text = " ".join(str(text).split())
    return text.replace(",", ";").replace('"', "'")[:300]


def _rows(task, status, errors=None, frames_total=0, cpu_s=math.nan, crlb=None):
    rows = []
    for i, q in enumerate(QUANTITY_NAMES):
        e = (errors or {}).get(q)
        present = bool(e and e["present"])
        rows.append({
            "scenario": task.entry.name, "seed": task.seed, "estimator": task.estimator,
            "quantity": q, "unit": UNITS[q],
            "rms": e["rms"] if present else math.nan,
            "bias": e["mean"] if present else math.nan,
            "std": e["std"] if present else math.nan,
            "crlb": float(crlb[i]) if crlb is not None else math.nan,
            "z_rms": e["z_rms"] if present else math.nan,
            "within_3sigma": e["within_3sigma"] if present else math.nan,
            "frames": int(e["n"]) if present else 0, "frames_total": int(frames_total),
            "cpu_s": float(cpu_s), "log_s": task.duration_s,
            "definition": task.entry.definition, "status": status})
    return rows


def error_rows(task, exc):
    """The rows of a run that failed with ``exc``: values empty, the error in ``status``."""
    return _rows(task, "error: " + _clean_message(f"{type(exc).__name__}: {exc}"))


def run_task(task):
    """Run one suite task: build the log, run the estimator, score it.

    The task function of every dispatch (in-process and Dask workers). Never raises for a
    failing run: its rows carry ``status`` ``error: Type: message``.

    Parameters
    ----------
    task : Task

    Returns
    -------
    list of dict
        One row per quantity (:data:`COLUMNS`), SI units.
    """
    from vgraph.suite.logs import build_log

    try:
        log = build_log(task.entry, task.seed, task.duration_s)
        # The worker's thread: Dask threads share one process's CPU clock.
        estimates, errors, seconds = _run_estimator(log, task.estimator, time.thread_time)
        n = len(np.asarray(estimates["t_s"]))
        crlb = _crlb(task, log, estimates)
        return _rows(task, "ok", errors, frames_total=n, cpu_s=seconds, crlb=crlb)
    except Exception as exc:     # a failing run is recorded, not raised: the suite goes on
        if os.environ.get("VGRAPH_SUITE_DEBUG"):
            traceback.print_exc()
        return error_rows(task, exc)


def _run_estimator(log, name, clock):
    """(estimates, evaluation, CPU s) of one estimator on a log."""
    from vgraph.compare import compare

    result = compare(log, (name,), clock=clock)[name]
    return result.estimates, result.errors, result.seconds


def _crlb(task, log, estimates):
    """Per quantity, the RMS of the run's bound over the frames its estimates score."""
    from vgraph.bounds import QUANTITIES, bound_over_frames
    from vgraph.evaluate import associate
    from vgraph.suite.logs import run_bounds

    bound = run_bounds(task.entry, task.seed, task.duration_s, log)
    pairs = associate(estimates, log.truth)
    kind = "graph" if task.estimator in GRAPH_ESTIMATORS else "frame"
    return bound_over_frames(bound[kind], [pairs[q]["t_s"] for q in QUANTITIES])


# --------------------------------------------------------------------------------------------
# results.csv


def _format(name, value):
    if name in _FLOATS:
        return "" if not np.isfinite(value) else repr(float(value))
    return str(value)


def format_results(rows):
    """``results.csv``'s text: the header and the rows (empty cells for NaN)."""
    lines = [",".join(COLUMNS)]
    for row in rows:
        lines.append(",".join(_format(c, row[c]) for c in COLUMNS))
    return "\n".join(lines) + "\n"


def read_results(path):
    """Rows of a ``results.csv`` written by the suite.

    Returns
    -------
    list of dict
        As :func:`run_task`'s rows.

    Raises
    ------
    LogFormatError
        Not a suite results file (header), or a malformed line (naming the line).
    """
    text = read_text(path)
    reader = csv.reader(io.StringIO(text))
    header = next(reader, None)
    if header is None or tuple(h.strip() for h in header) != COLUMNS:
        raise LogFormatError(f"{path}, line 1: not a suite results file (expected the header "
                             f"{','.join(COLUMNS)}); remove it or choose another --out")
    rows = []
    for fields in reader:
        if not fields:
            continue
        where = f"{path}, line {reader.line_num}"
        if len(fields) != len(COLUMNS):
            raise LogFormatError(f"{where}: {len(fields)} fields, expected {len(COLUMNS)}")
        row = dict(zip(COLUMNS, (f.strip() for f in fields)))
        try:
            for c in _FLOATS:
                row[c] = float(row[c]) if row[c] else math.nan
            for c in _INTS:
                row[c] = int(row[c])
        except ValueError:
            raise LogFormatError(f"{where}: column {c}: not a number: {row[c]!r}") from None
        if row["quantity"] not in QUANTITY_NAMES:
            raise LogFormatError(f"{where}: column quantity: unknown {row['quantity']!r}")
        rows.append(row)
    return rows


def _run_key(row):
    return (row["scenario"], row["seed"], row["estimator"])


class ResultsFile:
    """The rows of ``results.csv`` by run, rewritten atomically after each run."""

    def __init__(self, path, order):
        self.path = path
        self.order = order          # run key -> sort position (the suite's order)
        self.runs = {}
        if os.path.exists(path):
            for row in read_results(path):
                self.runs.setdefault(_run_key(row), []).append(row)

    def finished(self, key):
        rows = self.runs.get(key)
        return bool(rows) and all(r["status"] == "ok" for r in rows)

    def check_definition(self, task):
        """Refuse to mix runs of another definition of an entry (or another log length)."""
        rows = self.runs.get(task.key)
        if not rows:
            return
        row = rows[0]
        if row["definition"] != task.entry.definition or not math.isclose(
                row["log_s"], task.duration_s):
            raise ValueError(
                f"{self.path}: {task.entry.name} seed {task.seed} {task.estimator} was run "
                f"from another definition or log length (definition {row['definition']}, "
                f"{row['log_s']:g} s; now {task.entry.definition}, {task.duration_s:g} s): "
                "choose another --out (or remove the file)")

    def record(self, rows):
        self.runs[_run_key(rows[0])] = rows
        # Created with the first row: a suite that fails to start leaves nothing behind.
        os.makedirs(os.path.dirname(self.path), exist_ok=True)
        replace_file(self.path, format_results(self.rows()), newline="")

    def rows(self):
        keys = sorted(self.runs, key=lambda k: (self.order.get(k, (1, k)), k))
        return [r for k in keys for r in self.runs[k]]


# --------------------------------------------------------------------------------------------
# Dispatch


def _local_client(workers):
    import logging

    from distributed import Client, LocalCluster

    # One thread per worker process: the estimators are single-threaded Python and GTSAM, and
    # a worker's CPU clock then belongs to its one run.
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=None, silence_logs=logging.ERROR)
    return Client(cluster), cluster


def _remote_client(address):
    from distributed import Client

    try:
        return Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise OSError(f"--scheduler {address}: cannot connect ({exc})") from None


def _submit_all(client, tasks):
    """Futures of the tasks on ``client``, and a map back to their tasks."""
    futures = {}
    for task in tasks:
        fut = client.submit(run_task, task, pure=False,
                            key=f"vgraph-suite-{task.entry.name}-{task.seed}-{task.estimator}"
                                f"-{time.time_ns()}")
        futures[fut] = task
    return futures


def run_suite(entries, seeds, estimators, out_dir, quick=False, dispatch=None, workers=None,
              scheduler=None, progress=True):
    """Run estimators x entries x seeds and write ``out_dir/results.csv`` and ``summary.md``.

    Parameters
    ----------
    entries : list of vgraph.suite.entries.SuiteEntry
    seeds : sequence of int
        Seeds of the pixel noise, track subset and outliers of each run.
    estimators : sequence of str
        Names of :func:`estimator_names`.
    out_dir : path
        Created with the first finished run if missing (its parent must exist); finished runs
        already in its ``results.csv`` are skipped.
    quick : bool
        Logs cut to :data:`vgraph.suite.entries.QUICK_DURATION_S`.
    dispatch : {"serial"}, distributed.Client or None
        ``"serial"``: every run in this process, in order; a Client: its cluster; None: a new
        ``distributed.LocalCluster`` of ``workers`` processes (or the scheduler at
        ``scheduler``).
    workers : int, optional
        Worker processes of the local cluster (default: the machine's cores).
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://HOST:PORT``).
    progress : bool
        A line per finished run on stderr.

    Returns
    -------
    results : list of dict
        Every row of ``results.csv`` (also those of earlier calls), in the suite's order.
    counts : dict
        ``runs`` (this call's selection), ``skipped`` (already finished), ``ran``, ``failed``.
    """
    from vgraph.suite.summary import write_summary

    unknown = [e for e in estimators if e not in estimator_names()]
    if unknown or not estimators:
        raise ValueError(f"unknown estimator(s) {', '.join(unknown) or '(none given)'}; known: "
                         f"{', '.join(estimator_names())}")
    if not entries:
        raise ValueError("no suite entries to run")
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("no seeds to run")
    out_dir = os.fspath(out_dir)
    if os.path.exists(out_dir) and not os.path.isdir(out_dir):
        raise FileExistsError(f"{out_dir}: exists and is not a directory")
    parent = os.path.dirname(os.path.abspath(out_dir))
    if not os.path.isdir(out_dir) and not os.path.isdir(parent):
        raise FileNotFoundError(f"{out_dir}: directory {parent} does not exist; create it first")
    summary_path = os.path.join(out_dir, SUMMARY_FILE)
    if os.path.exists(summary_path):
        from vgraph.suite.summary import check_summary_file

        check_summary_file(summary_path)

    tasks, order = [], {}
    for i, entry in enumerate(entries):
        for j, seed in enumerate(seeds):
            for k, name in enumerate(estimators):
                task = Task(entry, seed, name, entry.log_duration_s(quick))
                order[task.key] = (0, i, j, k)
                tasks.append(task)
    results = ResultsFile(os.path.join(out_dir, RESULTS_FILE), order)
    for task in tasks:
        results.check_definition(task)
    todo = [t for t in tasks if not results.finished(t.key)]
    counts = {"runs": len(tasks), "skipped": len(tasks) - len(todo), "ran": 0, "failed": 0}
    say = (lambda text: print(text, file=sys.stderr, flush=True)) if progress else (
        lambda text: None)
    say(f"[suite] {len(tasks)} runs ({len(entries)} entries x {len(seeds)} seeds x "
        f"{len(estimators)} estimators), {counts['skipped']} already in {results.path}")

    def done(task, rows):
        results.record(rows)
        counts["ran"] += 1
        status = rows[0]["status"]
        counts["failed"] += status != "ok"
        cpu = rows[0]["cpu_s"]
        say(f"[suite {counts['ran']}/{len(todo)}] {task.entry.name} seed {task.seed} "
            f"{task.estimator}: {status}" + (f", {cpu:.1f} s CPU" if np.isfinite(cpu) else ""))

    if todo:
        if dispatch == "serial":
            for task in todo:
                done(task, run_task(task))
        else:
            _run_dask(todo, done, dispatch, workers, scheduler)
    os.makedirs(out_dir, exist_ok=True)
    write_summary(summary_path, results.rows(), quick=quick)
    return results.rows(), counts


def _run_dask(todo, done, client, workers, scheduler):
    from distributed import as_completed

    cluster = None
    own = client is None
    if own:
        if scheduler:
            client = _remote_client(scheduler)
        else:
            client, cluster = _local_client(workers or os.cpu_count() or 1)
    futures = {}
    try:
        futures = _submit_all(client, todo)
        for fut in as_completed(futures):
            task = futures[fut]
            try:
                rows = fut.result()
            except Exception as exc:    # the worker died (KilledWorker) or the task was lost
                rows = error_rows(task, exc)
            done(task, rows)
    finally:
        for fut in futures:
            if not fut.done():
                fut.cancel()
        if own:
            client.close()
            if cluster is not None:
                cluster.close()
