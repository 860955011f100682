"""The shared argument types say what they expect, and the Meshcat of a live view listens on
loopback unless told otherwise (then a warning says what that exposes)."""

import argparse

import pytest

from drake_vrb.apps import arguments, teleop


@pytest.mark.parametrize("parse, good, bad", [
    (arguments.seconds, [("2", 2.0), ("1e3", 1000.0), ("0.25", 0.25)], ["0", "-1", "nan", "inf", "1e7", "", "x"]),
    (arguments.fraction, [("0", 0.0), ("0.05", 0.05)], ["1", "-0.1", "nan", "x"]),
    (arguments.integer_in(1, 255), [("1", 1), ("255", 255)], ["0", "256", "1.5", "1e2", "x", ""]),
    (arguments.memory_size, [("4G", 4 * 2 ** 30), ("512M", 512 * 2 ** 20), ("2.5GiB", 2.5 * 2 ** 30)],
     ["", "4X", "-1G", "1k"]),
    (arguments.listen_address, [("127.0.0.1", "127.0.0.1"), ("0.0.0.0", "0.0.0.0"), ("::1", "::1")],
     ["everywhere", "1.2.3", "224.0.0.1", ""]),
])
def test_argument_types(parse, good, bad):
    for text, value in good:
        assert parse(text) == value
    for text in bad:
        with pytest.raises(argparse.ArgumentTypeError, match="expected|multicast"):
            parse(text)


def test_the_meshcat_page_listens_on_loopback_unless_told(bound_addresses, capsys):
    meshcat = arguments.open_meshcat()
    assert bound_addresses(meshcat.port()) == ["127.0.0.1"]
    assert "warning" not in capsys.readouterr().err
    del meshcat
    exposed = arguments.open_meshcat("0.0.0.0")
    assert bound_addresses(exposed.port()) == ["0.0.0.0"]
    warning = capsys.readouterr().err
    assert "anyone who can reach this machine can watch the swarm and press the page's buttons" in warning
    assert f"ssh -N -L {exposed.port()}:127.0.0.1:{exposed.port()}" in warning


def test_teleop_listens_on_loopback_by_default(tmp_path, free_udp_port, bound_addresses, monkeypatch):
    """drake-vrb teleop --input mavlink without endpoint options: both sockets on 127.0.0.1."""
    from drake_vrb.apps import cli

    seen = {}
    real = teleop.run_teleop

    def recording(scenario, source, out_dir, meshcat=None, **kwargs):
        seen["mavlink"] = bound_addresses(source.endpoint.port, "udp")
        seen["meshcat"] = bound_addresses(meshcat.port())
        return real(scenario, source, out_dir, meshcat=meshcat, **kwargs)

    monkeypatch.setattr(teleop, "MAVLINK_PORT", free_udp_port)
    monkeypatch.setattr(teleop, "run_teleop", recording)
    assert cli.main(["teleop", "--input", "mavlink", "--duration", "0.2", "--out", str(tmp_path),
                     "--no-replay"]) == 0
    assert seen == {"mavlink": ["127.0.0.1"], "meshcat": ["127.0.0.1"]}
