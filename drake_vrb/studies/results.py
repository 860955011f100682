"""A sweep's results on disk and its table.

Output folder::

    results.csv, results.parquet   one row per run (columns below)
    plots/<axis>.png               every numeric figure against each axis
    runs/<key>/scenario.yaml       the run's resolved scenario: `drake-vrb simulate` replays it
    runs/<key>/summary.json        what `drake-vrb simulate` writes (plus log.npz, PNGs and
                                   replay.html when the sweep file's outputs ask for them)
    runs/<key>/result.json         status, error, wall time, host; written last, so a run with
                                   one is done (an interrupted sweep resumes from the others)

Columns: ``run`` (the key), ``family``, ``repetition``, ``seed``, one per grid axis (its dotted
path), ``session.cylinders`` and ``session.formation_requests`` (what a random session drew),
``scenario`` (the saved scenario, relative to the table), ``status`` (``ok``, ``diverged``,
``failed``: the run raised, ``lost``: its worker died), ``error``, ``run_wall_time`` (s, the
whole run in its worker), then every ``summary.json`` figure, nested ones by dotted key
(``rejected_operator_samples.out_of_range``), lists as JSON text.
"""

import dataclasses
import json
import math
import os
import pathlib
import re
import textwrap

import numpy as np
from matplotlib.figure import Figure

from drake_vrb.studies.sessions import write_scenario

try:
    import pyarrow
    import pyarrow.csv
    import pyarrow.parquet
except ImportError:  # the optional [sweep] dependencies; table writing says what to install
    pyarrow = None

OK, DIVERGED, FAILED, LOST = "ok", "diverged", "failed", "lost"
RESULT_FILE = "result.json"
SCENARIO_FILE = "scenario.yaml"
# Files of `drake-vrb simulate` a run may keep (the sweep file's outputs).
LOG_FILES = ("log.npz",)
PLOT_FILES = ("obstacle_distances.png", "min_separation.png", "tracking_error.png", "top_view.png")
REPLAY_FILES = ("replay.html",)
FAMILY_COLORS = ("C0", "C1", "C2", "C4", "C5", "C6", "C7", "C8", "C9")  # matplotlib's, without red (C3)


def write_atomically(path, data):
    """Write ``data`` (bytes or str) to ``path`` through a temporary file and a rename, so that
    an interrupted write never leaves a partial file."""
    path = pathlib.Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    temporary.write_bytes(data.encode() if isinstance(data, str) else data)
    os.replace(temporary, path)


class ResultStore:
    """The ``runs/`` folder of a sweep's output folder ``root``."""

    def __init__(self, root):
        self.root = pathlib.Path(root)
        self.runs = self.root / "runs"

    def folder(self, key):
        return self.runs / key

    def save_scenario(self, run):
        """Write ``run``'s resolved scenario to ``runs/<key>/scenario.yaml``; returns the scenario
        named after that file (so its summary names it, as ``drake-vrb simulate`` would)."""
        folder = self.folder(run.key)
        folder.mkdir(parents=True, exist_ok=True)
        path = folder / SCENARIO_FILE
        temporary = folder / f".{SCENARIO_FILE}.tmp"
        write_scenario(run.scenario.config, temporary)
        os.replace(temporary, path)
        return dataclasses.replace(run.scenario, source=str(path), base_dir=folder)

    def result(self, key):
        """The run's ``result.json`` as a dict, or None if it has none (or an unreadable one)."""
        try:
            return json.loads((self.folder(key) / RESULT_FILE).read_text())
        except (OSError, ValueError):
            return None

    def is_done(self, key):
        """A run is done once it has a result, unless its worker died (``lost``: tried again)."""
        result = self.result(key)
        return result is not None and result.get("status") != LOST

    def has_results(self):
        return any(self.runs.glob(f"*/{RESULT_FILE}"))

    def save_result(self, key, result):
        """Keep a run's result: its files (``result["files"]``: name -> bytes) first, then
        ``result.json`` (without the files)."""
        folder = self.folder(key)
        folder.mkdir(parents=True, exist_ok=True)
        result = dict(result)
        for name, data in result.pop("files", {}).items():
            write_atomically(folder / name, data)
        write_atomically(folder / RESULT_FILE, json.dumps(result, indent=2, allow_nan=False) + "\n")


def flatten(value, prefix=""):
    """Nested dicts as one dict with dotted keys; lists as JSON text."""
    out = {}
    for key, entry in value.items():
        name = f"{prefix}{key}"
        if isinstance(entry, dict):
            out.update(flatten(entry, f"{name}."))
        elif isinstance(entry, (list, tuple)):
            out[name] = json.dumps(entry)
        else:
            out[name] = entry
    return out


def table_rows(runs, store):
    """``(rows, figures)``: one dict per run that has a result (columns in the module
    docstring), and the names of the numeric figure columns (summary figures and wall time)."""
    leading = ["run", "family", "repetition", "seed", *dict.fromkeys(p for run in runs for p in run.params),
               *dict.fromkeys(f"session.{name}" for run in runs for name in run.session),
               "scenario", "status", "error", "run_wall_time"]
    rows, figures = [], {}
    for run in runs:
        result = store.result(run.key)
        if result is None:
            continue
        row = {"run": run.key, "family": run.family, "repetition": run.repetition, "seed": run.seed}
        row.update(run.params)
        row.update({f"session.{name}": count for name, count in run.session.items()})
        row.update({"scenario": f"runs/{run.key}/{SCENARIO_FILE}", "status": result["status"],
                    "error": result.get("error"), "run_wall_time": result.get("run_wall_time")})
        for name, value in flatten(result.get("summary") or {}).items():
            if name in ("scenario", "error"):  # the row's own columns say these
                continue
            column = f"summary.{name}" if name in leading else name
            row[column] = value
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                figures[column] = None
        rows.append(row)
    # Every row has every column, parameters first (a family may lack another's axes).
    names = list(dict.fromkeys([*leading, *(name for row in rows for name in row)]))
    return [{name: row.get(name) for name in names} for row in rows], [*figures, "run_wall_time"]


def require_pyarrow():
    if pyarrow is None:
        raise RuntimeError("writing the results table needs pyarrow: pip install 'drake-vrb[sweep]'")


def arrow_table(rows):
    """A pyarrow Table of ``rows``; a column of mixed types is written as text."""
    require_pyarrow()
    arrays = {}
    for name in rows[0] if rows else []:
        values = [row.get(name) for row in rows]
        try:
            arrays[name] = pyarrow.array(values)
        except (pyarrow.ArrowInvalid, pyarrow.ArrowTypeError):
            arrays[name] = pyarrow.array([None if v is None else str(v) for v in values])
    return pyarrow.table(arrays)


def write_table(rows, out_dir):
    """Write ``results.csv`` and ``results.parquet`` into ``out_dir``; returns their paths."""
    out_dir = pathlib.Path(out_dir)
    table = arrow_table(rows)
    paths = out_dir / "results.csv", out_dir / "results.parquet"
    for path, write in zip(paths, (pyarrow.csv.write_csv, pyarrow.parquet.write_table)):
        temporary = path.with_name(f".{path.name}.tmp")
        write(table, str(temporary))
        os.replace(temporary, path)
    return paths


def numeric(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def plot_against(rows, axis, figures, path):
    """One PNG: every figure in ``figures`` against the column ``axis`` (numbers on a numeric
    axis, else one slot per value), a colour and a mean per family (unless ``axis`` is the
    family), runs not ok in red; figures constant over all runs are listed below the panels
    instead of plotted. Returns the path, or None if no row has the axis."""
    rows = [row for row in rows if row.get(axis) is not None]
    if not rows:
        return None
    values = [row[axis] for row in rows]
    categories = None if all(numeric(v) for v in values) else list(dict.fromkeys(str(v) for v in values))
    x = np.array([categories.index(str(v)) if categories else v for v in values], dtype=float)
    failed = np.array([row["status"] != OK for row in rows])
    family = np.array(["" if axis == "family" else str(row.get("family")) for row in rows])
    varying, constant = [], []
    for name in figures:
        y = np.array([row.get(name) if numeric(row.get(name)) else np.nan for row in rows], dtype=float)
        finite = y[np.isfinite(y)]
        if finite.size and np.all(finite == finite[0]):
            constant.append((name, finite[0]))
        elif finite.size:
            varying.append((name, y))
    columns = min(4, max(1, len(varying)))
    panel_rows = max(1, math.ceil(len(varying) / columns))
    # Margins by hand: constrained layout would draw every panel twice (half the time).
    label_room = 1.2 if categories else 0.3  # inches under each row for its tick labels
    height = (2.3 + label_room) * panel_rows + 1.0
    figure = Figure(figsize=(3.4 * columns, height))
    figure.subplots_adjust(left=0.35 / columns, right=0.98, top=1 - 0.75 / height,
                           bottom=(0.5 + label_room) / height, wspace=0.35, hspace=label_room / 2.3 + 0.25)
    figure.suptitle(f"{len(rows)} runs: every figure against {axis} ({int(failed.sum())} not ok, in red)")
    for k, (name, y) in enumerate(varying):
        ax = figure.add_subplot(panel_rows, columns, k + 1)
        for i, group in enumerate(dict.fromkeys(family)):
            ok, color = (family == group) & ~failed, FAMILY_COLORS[i % len(FAMILY_COLORS)]
            ax.scatter(x[ok], y[ok], s=12, alpha=0.7, color=color, label=group or None)
            slots = np.unique(x[family == group])
            # (a value whose runs all lack the figure has no mean: NaN, not numpy's warning)
            means = [np.nanmean(v) if np.isfinite(v).any() else np.nan
                     for v in (y[(x == s) & (family == group)] for s in slots)]
            if categories:  # the mean of each value
                ax.scatter(slots, means, marker="_", s=300, color="black", lw=1.0)
            else:
                ax.plot(slots, means, color=color, lw=0.9)
        ax.scatter(x[failed], y[failed], s=16, color="tab:red", marker="x")
        if k == 0 and len(set(family)) > 1:
            ax.legend(fontsize=6)
        ax.set_title(name, fontsize=9)
        ax.tick_params(labelsize=7)
        if categories:
            ax.set_xticks(range(len(categories)), categories, rotation=30, ha="right")
        ax.grid(alpha=0.3)
    if constant:
        text = "constant over all runs: " + ", ".join(f"{name} = {value:g}" for name, value in constant)
        figure.text(0.01, 0.01, textwrap.fill(text, 40 * columns), fontsize=7, va="bottom")
    figure.savefig(path, dpi=90)
    return path


def plot_axes(runs):
    """The columns to plot the figures against: every grid axis, ``family`` when there are
    several and ``seed`` when there are random sessions."""
    axes = {}
    for run in runs:
        axes.update(dict.fromkeys(run.params))
    if len({run.family for run in runs}) > 1:
        axes["family"] = None
    if any(run.seed is not None for run in runs):
        axes["seed"] = None
    return list(axes)


def write_summary_plots(rows, figures, axes, out_dir):
    """``plots/<axis>.png`` for each of ``axes``; returns the paths written."""
    folder = pathlib.Path(out_dir) / "plots"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for axis in axes:
        name = re.sub(r"[^\w.-]+", "_", axis).strip("_")
        path = plot_against(rows, axis, figures, folder / f"{name}.png")
        if path is not None:
            paths.append(path)
    return paths
