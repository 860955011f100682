"""``drake-vrb fly`` end to end against ``drake-vrb vehicles``: five vehicles fly the paper's
experiments through the whole session with no collision -- measured from telemetry and from
the simulated vehicles' true states --, a scenario's flight volume becomes every vehicle's own
fence, and bad input gets a clear message."""

import json
import signal
import subprocess
import sys

import numpy as np
import pytest

from drake_vrb.apps import cli
from drake_vrb.monitoring.clearance import clearance_metrics

SESSION = ["discover", "preflight", "assign", "arm", "takeoff", "offboard", "to_slots", "return", "land"]


def start_vehicles(count, base, out, *extra):
    process = subprocess.Popen(
        [sys.executable, "-m", "drake_vrb.apps.cli", "vehicles", "--count", str(count), "--base-port", str(base),
         "--gcs-port", "0", "--out", str(out), *extra], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = [process.stdout.readline() for _ in range(count + 2)]  # the banner and one line per vehicle
    assert any(f"vehicle {count} (px4): API udp {base + 40 + count - 1} -> " in line for line in lines), lines
    return process


def stop(process):
    process.send_signal(signal.SIGTERM)  # the server writes --out on SIGTERM
    output, _ = process.communicate(timeout=30)
    assert process.returncode == 0, output
    return output


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["paper_exp1_five_quads", "paper_exp2_obstacles"])
def test_five_vehicles_fly_the_paper_experiments_without_collision(repo, tmp_path, vehicle_base_port, scenario,
                                                                   capsys):
    base = vehicle_base_port
    # Sped up 2x (fly follows the vehicles' clock). A loaded test machine can stall a process
    # for most of a second, longer than PX4's 1 s offboard-loss timeout at 2x (0.5 s of wall
    # time), so the vehicles wait 3 s before their failsafe, as a user sets COM_OF_LOSS_T
    # (tests/vehicles/test_simulated.py tests the default one).
    vehicles = start_vehicles(5, base, tmp_path / "vehicles", "--speedup", "2", "--param", "COM_OF_LOSS_T=3")
    try:
        code = cli.main(["fly", str(repo / "diagrams" / f"{scenario}.yaml"), "--vehicles",
                         f"udpin:127.0.0.1:{base}-{base + 9}", "--out", str(tmp_path / "fly")])
    finally:
        stop(vehicles)
    printed = capsys.readouterr().out
    summary = json.loads((tmp_path / "fly" / "summary.json").read_text())
    session = summary["session"]
    assert code == 0, (printed, session)
    assert [step["step"] for step in session["steps"]] == SESSION and all(step["ok"] for step in session["steps"])
    assert session["landed"] and session["error"] is None and session["lost"] == {}
    assert sorted(session["system_ids_by_slot"]) == [1, 2, 3, 4, 5]
    # The VRB phase (simulate's summary, from telemetry) and the whole session (telemetry).
    assert summary["collisions"] == 0 and summary["simulated_time"] == pytest.approx(
        {"paper_exp1_five_quads": 36.0, "paper_exp2_obstacles": 25.0}[scenario])
    assert summary["rms_tracking_error"] < 0.1
    assert summary["telemetry"]["collisions"] == 0 and summary["telemetry"]["samples"] > 500
    assert set(summary["tracking"]) == {"1", "2", "3", "4", "5"}
    assert all(entry["rms"] < 0.2 for entry in summary["tracking"].values())
    link = summary["link"]["vehicles"]
    assert all(entry["messages_lost"] == 0 and entry["targets_sent"] > 500 for entry in link.values())
    # The simulated vehicles' own true states agree: no collision, all back on the ground.
    truth = np.load(tmp_path / "vehicles" / "vehicles_log.npz")
    positions = truth["states"][:, :, :3]
    obstacles = np.load(tmp_path / "fly" / "log.npz")["obstacles"]
    metrics = clearance_metrics(truth["t"], positions, obstacles, 0.225)
    assert metrics["collisions"] == 0
    np.testing.assert_allclose(positions[-1, :, 2], 0.0, atol=1e-9)
    report = json.loads((tmp_path / "vehicles" / "vehicles.json").read_text())
    assert all(not v["armed"] and v["failsafes"] == 0 for v in report["vehicles"])
    log = np.load(tmp_path / "fly" / "link_log.npz")
    assert set(np.unique(log["sent_system_id"])) == {1, 2, 3, 4, 5} and len(log["received_t"]) > 1000


def fenced_scenario(repo, tmp_path):
    """The paper's Experiment I in a fenced field: a 32 x 26 m inclusion, an exclusion circle out
    of the swarm's way, an 8 m ceiling."""
    text = (repo / "diagrams" / "paper_exp1_five_quads.yaml").read_text().replace(
        "../formations/five_quads.yaml", str(repo / "formations" / "five_quads.yaml"))
    path = tmp_path / "fenced.yaml"
    path.write_text(text + "flight_volume:\n  ceiling: 8.0\n  margin: 0.2\n"
                    "  inclusion: {polygon: [[-12.0, -12.0], [20.0, -12.0], [20.0, 14.0], [-12.0, 14.0]]}\n"
                    "  exclusions: [{center: [-8.0, 10.0], radius: 1.5}]\n")
    return path


@pytest.mark.slow
def test_fly_uploads_the_flight_volume_as_every_vehicles_fence(repo, tmp_path, vehicle_base_port, capsys):
    """By default with a volume: uploaded after preflight, read back, GF_ACTION / GF_MAX_VER_DIST
    set; the flight stays inside (no breach reported, none counted by the vehicles)."""
    base = vehicle_base_port
    scenario = str(fenced_scenario(repo, tmp_path))
    vehicles = start_vehicles(5, base, tmp_path / "vehicles", "--speedup", "2", "--param", "COM_OF_LOSS_T=3")
    try:
        code = cli.main(["fly", scenario, "--vehicles", f"udpin:127.0.0.1:{base}-{base + 9}", "--out",
                         str(tmp_path / "fly"), "--duration", "6", "--fence-action", "return"])
    finally:
        stop(vehicles)
    printed = capsys.readouterr().out
    session = json.loads((tmp_path / "fly" / "summary.json").read_text())["session"]
    assert code == 0, (printed, session)
    assert [step["step"] for step in session["steps"]] == SESSION[:2] + ["fence"] + SESSION[2:]
    fence = session["fence"]
    assert fence["uploaded"] and fence["items"] == 5 and fence["action"] == "return" and fence["breaches"] == {}
    assert fence["parameters"] == {str(i): {"GF_ACTION": 3.0, "GF_MAX_VER_DIST": 8.0} for i in range(1, 6)}
    assert "fence uploaded to every vehicle: inclusion polygon (4 vertices), exclusion circle (r 1.5 m)" in printed
    report = json.loads((tmp_path / "vehicles" / "vehicles.json").read_text())
    assert [(v["fence_items"], v["fence_breaches"]) for v in report["vehicles"]] == [(5, 0)] * 5


def test_fly_reports_bad_input_and_missing_vehicles(repo, tmp_path, capsys, free_udp_port):
    scenario = str(repo / "diagrams" / "paper_exp1_five_quads.yaml")
    assert cli.main(["fly", scenario, "--upload-fence"]) == 2
    assert "paper_exp1_five_quads.yaml has no flight_volume fence zone or ceiling to upload" in capsys.readouterr().err
    assert cli.main(["fly", scenario, "--vehicles", "tcp:127.0.0.1:5760"]) == 2
    assert "expected udpin:HOST:PORT" in capsys.readouterr().err
    assert cli.main(["fly", str(tmp_path / "none.yaml")]) == 2
    assert "no such scenario file" in capsys.readouterr().err
    assert cli.main(["fly", scenario, "--origin", "95,8,488"]) == 2
    assert "latitude must be in [-90, 90]" in capsys.readouterr().err
    # Nobody there: discovery fails with a message, and there is nothing to land.
    code = cli.main(["fly", scenario, "--vehicles", f"udpin:127.0.0.1:{free_udp_port}", "--out", str(tmp_path / "f"),
                     "--rate", "20", "--discover-timeout", "1"])
    captured = capsys.readouterr()
    assert code == 1 and "discover: heard 0 of 5 vehicles within 1 s" in captured.err
    summary = json.loads((tmp_path / "f" / "summary.json").read_text())
    assert summary["session"]["steps"][0]["ok"] is False and summary["session"]["landed"]


def test_vehicles_command_reports_bad_input(tmp_path, capsys, vehicle_base_port):
    assert cli.main(["vehicles", "--home", "47,8"]) == 2
    assert "expected LAT,LON,ALT" in capsys.readouterr().err
    assert cli.main(["vehicles", "--count", "251"]) == 2
    assert "at most 250 vehicles" in capsys.readouterr().err
    assert cli.main(["vehicles", "--param", "NO_SUCH=1", "--base-port", str(vehicle_base_port)]) == 2
    assert "'NO_SUCH': not a parameter of the simulated px4" in capsys.readouterr().err
    assert cli.main(["vehicles", "--allow-unsigned"]) == 2
    assert "--allow-unsigned needs --signing-key" in capsys.readouterr().err
    key = tmp_path / "key"
    key.write_text("secret")
    key.chmod(0o644)
    assert cli.main(["vehicles", "--signing-key", str(key)]) == 2
    assert "group or others may access it" in capsys.readouterr().err
    # A taken port fails loudly (no SO_REUSEADDR: two servers never share a vehicle's port).
    process = start_vehicles(1, vehicle_base_port, tmp_path / "v")
    try:
        assert cli.main(["vehicles", "--base-port", str(vehicle_base_port), "--gcs-port", "0"]) == 2
        assert "Address already in use" in capsys.readouterr().err
    finally:
        output = stop(process)
    assert "simulated" in output and (tmp_path / "v" / "vehicles.json").exists()
