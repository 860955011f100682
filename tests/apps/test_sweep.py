"""`drake-vrb sweep` without Ray: bad input is a one-line error and exit code 2, and the first
Ctrl-C or SIGTERM only asks the sweep to stop. (The sweeps themselves: tests/studies/test_runner.py.)"""

import os
import signal

import pytest

from drake_vrb.apps import cli
from drake_vrb.apps.sweep import stop_requests


@pytest.mark.parametrize("text, args, message", [
    ("scenario: missing.yaml\n", [], "scenario: no such file"),
    ("scenario: {repo}/diagrams/paper_exp2_obstacles.yaml\ngrid: {{fields.nope: [1.0]}}\n", [],
     "unknown scenario key 'fields.nope'"),
    ("scenario: {repo}/diagrams/paper_exp2_obstacles.yaml\n", ["--workers", "0"], "--workers"),
])
def test_bad_input_is_an_error_naming_the_problem(tmp_path, capsys, repo, text, args, message):
    path = tmp_path / "sweep.yaml"
    path.write_text(text.format(repo=repo))
    assert cli.main(["sweep", str(path), "--out", str(tmp_path / "out"), *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_the_first_signal_asks_to_stop_the_second_acts_as_before(signum):
    received = []
    previous = signal.signal(signum, lambda s, frame: received.append(s))
    try:
        with stop_requests() as stop:
            assert not stop.is_set()
            os.kill(os.getpid(), signum)
            assert stop.is_set() and stop.signum == signum and received == []
            os.kill(os.getpid(), signum)  # the handler from before is back
            assert received == [signum]
        os.kill(os.getpid(), signum)  # and stays after the sweep
        assert received == [signum, signum]
    finally:
        signal.signal(signum, previous)
