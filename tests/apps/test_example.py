"""The single-quad example runs end to end and tracks its minimum-snap reference."""

import argparse
import re

import numpy as np
import pytest

from drake_vrb.apps import example as example_single_quad


def parse(argv):
    parser = argparse.ArgumentParser()
    example_single_quad.add_arguments(parser)
    return parser.parse_args(argv)


def test_defaults():
    args = parse([])
    assert str(args.out) == "out/single_quad" and args.duration is None and not args.meshcat


def test_example_writes_replay_and_plot_and_tracks(tmp_path, capsys):
    out = tmp_path / "single"
    assert example_single_quad.run(parse(["--out", str(out), "--duration", "2"])) == 0
    printed = capsys.readouterr().out
    for name in ("replay.html", "tracking.png", "log.npz"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
        assert name in printed
    html = (out / "replay.html").read_text()
    assert not re.search(r"<script[^>]+src\s*=\s*[\"']?https?:", html, re.I)
    assert (out / "tracking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    log = np.load(out / "log.npz")
    t, error = log["t"], log["tracking_error"]
    assert t[-1] == pytest.approx(2.0)
    # The reference moves (this is not a hover test) ...
    reference = log["flat_reference"][:, 0, :3]
    assert np.linalg.norm(reference[-1] - reference[0]) > 0.3
    # ... and the flatness feed-forward + SE(3) feedback follow it closely. The reference
    # starts at rest at the initial state, so the error is small from the start.
    assert error.max() < 0.002  # m (measured about 0.2 mm)
    assert np.all(np.isfinite(log["states"]))


def test_cli_dispatches_to_the_example(tmp_path):
    from drake_vrb.apps import cli
    assert cli.main(["example", "--out", str(tmp_path / "cli"), "--duration", "0.5"]) == 0
    assert (tmp_path / "cli" / "replay.html").is_file()
