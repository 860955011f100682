"""The command line as a user meets it: every command refuses bad arguments with exit code 2
and a message (no traceback), stop signals keep the outputs and give 128 + the signal number,
an interruption during start-up ends cleanly."""

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

from drake_vrb.apps.cli import main as cli_main

REPO = pathlib.Path(__file__).resolve().parent.parent.parent
EXP1 = str(REPO / "diagrams" / "paper_exp1_five_quads.yaml")
FIVE = str(REPO / "formations" / "five_quads.yaml")

# (arguments, what the message must name)
BAD_ARGUMENTS = [
    (["simulate", EXP1, "--duration", "0"], "--duration"),
    (["simulate", EXP1, "--duration", "-1"], "--duration"),
    (["simulate", EXP1, "--duration", "nan"], "--duration"),
    (["simulate", EXP1, "--duration", "inf"], "--duration"),
    (["simulate", EXP1, "--duration", "1e400"], "--duration"),
    (["simulate", EXP1, "--duration", "ten"], "--duration"),
    (["simulate", EXP1, "--out", ""], "--out"),
    (["simulate", EXP1, "--out", "/proc/x"], "--out"),
    (["simulate", EXP1, "--out", "/dev/null"], "--out"),
    (["simulate", EXP1, "--out", FIVE], "--out"),  # an existing file
    (["simulate", EXP1, "--plant", "rk9"], "--plant"),
    (["simulate", EXP1, "--environment", "mars"], "--environment"),
    (["simulate", EXP1, "--environment", "outdoor_gps", "--plant", "drake"], "swarm_rk4"),
    (["vehicles", "--environment", "mars"], "--environment"),
    (["simulate", EXP1, "--max-memory", "lots"], "--max-memory"),
    (["simulate", EXP1, "--listen", "everywhere"], "--listen"),
    (["simulate", "/nonexistent.yaml"], "no such scenario file"),
    (["simulate", "/dev/zero"], "not a regular file"),
    (["simulate", "/usr"], "is a directory"),
    (["simulate", FIVE], "unknown key"),  # a formation library is not a scenario
    (["teleop", EXP1, "--duration", "0"], "--duration"),
    (["teleop", EXP1, "--duration", "-1"], "--duration"),
    (["teleop", EXP1, "--duration", "nan"], "--duration"),
    (["teleop", EXP1, "--stale-timeout", "0"], "--stale-timeout"),
    (["teleop", EXP1, "--deadzone", "1.5"], "--deadzone"),
    (["teleop", EXP1, "--input", "telepathy"], "--input"),
    (["teleop", EXP1, "--input", "mavlink", "--mavlink-endpoint", "flight.tlog"], "--mavlink-endpoint"),
    (["teleop", EXP1, "--input", "mavlink", "--mavlink-endpoint", "udpin:0.0.0.0:99999"], "--mavlink-endpoint"),
    (["teleop", EXP1, "--input", "mavlink", "--allow-sysid", "256"], "--allow-sysid"),
    (["teleop", EXP1, "--input", "mavlink", "--signing-key", "/nonexistent.key"], "--signing-key"),
    (["teleop", EXP1, "--input", "mavlink", "--listen", "::", "--duration", "1"], "--listen"),
    (["teleop", EXP1, "--input", "keyboard", "--allow-sysid", "255"], "--allow-sysid"),
    (["teleop", EXP1, "--out", "/dev/null"], "--out"),
    (["formations", "show", FIVE, "-o", "figure.xyz"], "-o/--output"),
    (["formations", "show", FIVE, "-o", "/proc/figure.png"], "-o/--output"),
    (["formations", "show", FIVE, "-o", "out.png", "--dpi", "0"], "--dpi"),
    (["formations", "show", FIVE, "-o", "out.png", "--dpi", "1e9"], "--dpi"),
    (["formations", "show", "/usr/bin/env"], "not a UTF-8 text file"),  # a binary file
    (["formations", "check", "/usr/bin/env"], "not a UTF-8 text file"),
    (["formations", "check", FIVE, "--duration", "0"], "--duration"),
    (["formations", "check", FIVE, "--duration", "inf"], "--duration"),
    (["formations", "check", EXP1], "unknown key"),  # a scenario is not a formation library
    (["formations"], "formations_command"),
    (["example", "--duration", "nan"], "--duration"),
    (["example", "--out", "/dev/null"], "--out"),
    (["example", "--params", "jumbo"], "--params"),
    (["flyaway"], "invalid choice"),
    ([], "required"),
]


@pytest.mark.parametrize("argv, named", BAD_ARGUMENTS, ids=[" ".join(a[:1] + a[2:])[:60] for a, _ in BAD_ARGUMENTS])
def test_bad_arguments_exit_2_with_a_message_and_no_traceback(argv, named, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    try:
        code = cli_main(argv)
    except SystemExit as exit:  # argparse
        code = exit.code
    out, err = capsys.readouterr()
    assert code == 2, (out, err)
    assert named in err and "Traceback" not in out + err and "internal error" not in err
    assert not list(tmp_path.iterdir())  # nothing written


def start(argv, **kwargs):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "drake_vrb.apps.cli", *argv], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env, **kwargs)


def wait_for_line(stream, text, timeout=120.0):
    """Read lines of ``stream`` until one contains ``text``; returns the lines read."""
    lines, end = [], time.monotonic() + timeout
    while time.monotonic() < end:
        line = stream.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            return lines
    raise AssertionError(f"{text!r} not seen in {lines}")


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT], ids=lambda s: s.name)
def test_a_stop_signal_mid_run_keeps_every_output(tmp_path, signum):
    process = start(["simulate", EXP1, "--duration", "60", "--out", str(tmp_path)])
    wait_for_line(process.stderr, "s sim")  # the first progress line: the run is flying
    process.send_signal(signum)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 128 + signum, err
    assert "Traceback" not in out + err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_signal"] == signum.name and 0 < summary["simulated_time"] < 60
    assert summary["outputs_complete"] and set(summary["outputs"]) == {
        "summary.json", "log.npz", "obstacle_distances.png", "min_separation.png", "tracking_error.png",
        "top_view.png", "safety.png", "replay.html"}
    for name in summary["outputs"]:
        assert (tmp_path / name).stat().st_size > 0
    if signum != signal.SIGHUP:  # after SIGHUP the console is detached
        assert f"interrupted by {signum.name}" in err


@pytest.mark.slow
def test_sigterm_during_a_live_session_keeps_the_session(tmp_path, free_udp_port):
    process = start(["teleop", EXP1, "--input", "mavlink", "--mavlink-endpoint", f"udpin:127.0.0.1:{free_udp_port}",
                     "--out", str(tmp_path)])
    wait_for_line(process.stdout, "Ctrl-C ends the session")
    time.sleep(2.0)
    process.send_signal(signal.SIGTERM)
    out, err = process.communicate(timeout=120)
    assert process.returncode == 143, err
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_signal"] == "SIGTERM" and summary["simulated_time"] > 1.0
    assert {"operator.yaml", "scenario.yaml", "log.npz", "replay.html"} <= set(summary["outputs"])
    assert "operator:" not in (tmp_path / "operator.yaml").read_text() and "joystick" in (
        tmp_path / "operator.yaml").read_text()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=lambda s: s.name)
def test_a_signal_during_start_up_ends_cleanly(tmp_path, signum):
    process = start(["simulate", EXP1, "--out", str(tmp_path / "out")])
    time.sleep(0.5)  # importing pydrake, loading the scenario
    process.send_signal(signum)
    out, err = process.communicate(timeout=60)
    if process.returncode == 0:  # (a very fast machine finished first)
        return
    assert process.returncode == 128 + signum, err
    assert "Traceback" not in out + err and f"interrupted by {signum.name}" in err
