"""The output folder: unusable folders are refused before a run, outputs are atomic, a stale
summary is removed, and a write error (a full disk, injected) keeps what could be written."""

import errno
import json
import os
import pathlib

import numpy as np
import pytest

from drake_vrb.apps.cli import main as cli_main
from drake_vrb.monitoring.outputs import OutputDirError, RunOutputs, check_output_dir
from drake_vrb.scenario import load_scenario
from drake_vrb.simulation import exit_code, run_simulation

REPO = pathlib.Path(__file__).resolve().parent.parent.parent


@pytest.mark.parametrize("path, message", [
    ("", "the output folder name is empty"),
    ("/dev/null", "exists and is not a folder"),
    ("/proc/x", "cannot write in /proc"),
    ("/proc/self/x/y", "is not a folder|cannot write"),
])
def test_unusable_output_folders_are_refused(path, message):
    with pytest.raises(OutputDirError, match=message):
        check_output_dir(path)


def test_checking_an_output_folder_creates_nothing(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputDirError, match="exists and is not a folder"):
        check_output_dir(tmp_path / "file")
    assert check_output_dir(tmp_path / "a" / "b") == tmp_path / "a" / "b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_a_run_folder_starts_without_the_outputs_of_an_earlier_run(tmp_path):
    for name in ("summary.json", "log.npz", ".log.partial-99.npz", "notes.txt"):
        (tmp_path / name).write_text("old")
    outputs = RunOutputs(tmp_path, ("summary.json", "log.npz"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]  # the user's file stays
    assert outputs.write_text("summary.json", "{}") == tmp_path / "summary.json"
    assert outputs.written == ["summary.json"] and not outputs.errors


def disk_full(path, written=b"half a file"):
    """What a full disk does to a write: part of the file, then ENOSPC."""
    pathlib.Path(path).write_bytes(written)
    raise OSError(errno.ENOSPC, "No space left on device", str(path))


def test_a_failed_write_leaves_no_partial_file_and_the_next_output_is_still_written(tmp_path):
    outputs = RunOutputs(tmp_path)
    assert outputs.write("log.npz", disk_full) is None
    assert outputs.errors == {"log.npz": f"No space left on device ({tmp_path}/.log.partial-{os.getpid()}.npz)"}
    assert outputs.write_text("summary.json", "{}") is not None
    assert sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]


def test_a_full_disk_during_a_run_keeps_the_summary_and_reports_the_error(tmp_path, monkeypatch, capsys):
    """The log is the second output: with the disk full from then on, summary.json (first) is
    complete and says what could not be written; the CLI exits 1 and says so."""
    from drake_vrb import simulation

    def savez_on_a_full_disk(path, **arrays):
        disk_full(path)

    monkeypatch.setattr(simulation.np, "savez_compressed", savez_on_a_full_disk)
    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")
    summary = run_simulation(scenario, tmp_path / "run", duration=0.5, progress=False)
    assert list(summary["write_errors"]) == ["log.npz"] and "No space left" in summary["write_errors"]["log.npz"]
    assert exit_code(summary) == 1
    written = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert written["write_errors"] == summary["write_errors"] and not written["outputs_complete"]
    assert written["simulated_time"] == 0.5 and "log.npz" not in written["outputs"]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == sorted(written["outputs"])
    assert "replay.html" in written["outputs"]

    code = cli_main(["simulate", str(REPO / "diagrams" / "paper_exp2_obstacles.yaml"), "--duration", "0.25",
                     "--out", str(tmp_path / "cli"), "--no-progress"])
    assert code == 1
    err = capsys.readouterr().err
    assert "could not write" in err and "log.npz" in err and "No space left on device" in err


def test_summary_first_and_replay_last(tmp_path, monkeypatch):
    """The order of value: when every write after the summary fails, the summary is there."""
    order = []
    original = RunOutputs.write

    def recording(self, name, write_to):
        order.append(name)
        return original(self, name, write_to)

    monkeypatch.setattr(RunOutputs, "write", recording)
    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")
    run_simulation(scenario, tmp_path, duration=0.25, progress=False)
    assert order[0] == "summary.json" and order[1] == "log.npz" and order[-2:] == ["replay.html", "summary.json"]
    with np.load(tmp_path / "log.npz") as log:
        assert log["t"][-1] == pytest.approx(0.25)
