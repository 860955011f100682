"""The results on disk and the table: results are written whole or not at all, a lost run is not
done, rows carry every column in order, mixed columns survive CSV and Parquet, and the summary
plots chart what varies."""

import json
import warnings

import pyarrow.csv
import pyarrow.parquet
import pytest

from drake_vrb.studies.plan import Run
from drake_vrb.studies.results import (
    ResultStore,
    flatten,
    plot_axes,
    table_rows,
    write_summary_plots,
    write_table,
)


def test_flatten_nested_figures_with_dotted_keys():
    assert flatten({"a": 1, "b": {"c": 2.5, "d": {"e": None}}, "f": [{"g": 1}], "h": "x"}) == {
        "a": 1, "b.c": 2.5, "b.d.e": None, "f": '[{"g": 1}]', "h": "x"}


def make_run(key, family="f", params=None, seed=None, session=None):
    return Run(key, family, params or {}, seed, 0, None, session or {})


def result(status, **summary):
    return {"status": status, "error": None if status == "ok" else "boom", "run_wall_time": 1.5,
            "summary": {"min_separation": 1.0, "collisions": 0, "error": None, "scenario": "x",
                        "rejected_operator_samples": {"out_of_range": 0}, **summary},
            "files": {"summary.json": b"{}"}}


def test_a_run_is_done_once_its_result_is_written_unless_its_worker_died(tmp_path):
    store = ResultStore(tmp_path)
    assert not store.has_results() and store.result("a") is None
    store.save_result("a", result("ok"))
    store.save_result("b", {"status": "lost", "error": "WorkerCrashedError: ..."})
    (tmp_path / "runs" / "c").mkdir()
    (tmp_path / "runs" / "c" / "result.json").write_text('{"status": "ok", "err')  # cut short
    assert store.has_results()
    assert store.is_done("a") and not store.is_done("b") and not store.is_done("c")
    assert (tmp_path / "runs" / "a" / "summary.json").read_bytes() == b"{}"
    assert "files" not in json.loads((tmp_path / "runs" / "a" / "result.json").read_text())
    assert not list(tmp_path.glob("runs/*/.*"))  # no temporary files left behind


def test_rows_have_every_column_parameters_first(tmp_path):
    store = ResultStore(tmp_path)
    runs = [make_run("a", "grid", {"vrb_dynamics.e1": 3.0}),
            make_run("b", "sessions", {"plant": "swarm"}, seed=4, session={"cylinders": 2}),
            make_run("c", "grid", {"vrb_dynamics.e1": 6.0})]  # no result: not in the table
    store.save_result("a", result("ok", plant="figure named like an axis"))
    store.save_result("b", result("diverged", min_separation=0.2))
    rows, figures = table_rows(runs, store)
    assert [row["run"] for row in rows] == ["a", "b"]
    assert list(rows[0])[:11] == ["run", "family", "repetition", "seed", "vrb_dynamics.e1", "plant",
                                  "session.cylinders", "scenario", "status", "error", "run_wall_time"]
    assert list(rows[0]) == list(rows[1])
    assert rows[0]["plant"] is None and rows[0]["summary.plant"] == "figure named like an axis"
    assert rows[1]["vrb_dynamics.e1"] is None and rows[1]["seed"] == 4 and rows[1]["error"] == "boom"
    assert rows[1]["rejected_operator_samples.out_of_range"] == 0 and rows[1]["min_separation"] == 0.2
    assert rows[0]["scenario"] == "runs/a/scenario.yaml" and "summary.scenario" not in rows[0]
    assert figures == ["min_separation", "collisions", "rejected_operator_samples.out_of_range", "run_wall_time"]
    assert plot_axes(runs) == ["vrb_dynamics.e1", "plant", "family", "seed"]


def test_csv_and_parquet_hold_the_same_rows_mixed_columns_as_text(tmp_path):
    rows = [{"run": "a", "x": 3, "mixed": 1.5, "flag": True, "none": None},
            {"run": "b", "x": 4.5, "mixed": "fast", "flag": False, "none": None}]
    csv_path, parquet_path = write_table(rows, tmp_path)
    parquet = pyarrow.parquet.read_table(parquet_path).to_pylist()
    assert parquet == [{"run": "a", "x": 3.0, "mixed": "1.5", "flag": True, "none": None},
                       {"run": "b", "x": 4.5, "mixed": "fast", "flag": False, "none": None}]
    csv = pyarrow.csv.read_csv(csv_path).to_pylist()
    assert [(row["run"], row["x"], str(row["mixed"]), row["flag"]) for row in csv] == [
        ("a", 3.0, "1.5", True), ("b", 4.5, "fast", False)]


@pytest.mark.parametrize("axis, values", [("vrb_dynamics.e1", [3.0, 6.0, 6.0]), ("quadrotor.preset", ["a", "b", "a"])])
def test_summary_plots_chart_each_axis(tmp_path, axis, values):
    rows = [{"run": str(i), "status": "ok" if i else "failed", axis: v, "m": float(i), "c": 1}
            for i, v in enumerate(values)]
    rows.append({"run": "other family", "status": "ok", "m": 5.0, "c": 1})  # has no such axis
    (path,) = write_summary_plots(rows, ["m", "c"], [axis, "missing"], tmp_path)
    assert path.parent == tmp_path / "plots" and path.stat().st_size > 5_000


def test_a_value_whose_runs_all_lack_a_figure_is_plotted_without_a_warning(tmp_path):
    """A run without a figure (a failed run's NaN) leaves its value with no mean: a gap in the
    line, and no 'Mean of empty slice' on the user's terminal."""
    rows = [{"run": str(i), "status": "ok", "vrb_dynamics.e1": e1, "m": m}
            for i, (e1, m) in enumerate([(3.0, 1.0), (6.0, float("nan")), (9.0, 2.0)])]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        (path,) = write_summary_plots(rows, ["m"], ["vrb_dynamics.e1"], tmp_path)
    assert path.stat().st_size > 5_000
