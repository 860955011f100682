"""End to end: the paper's scenarios through ``run_simulation``, checked from the files they write."""

import dataclasses
import json
import os
import pathlib
import re
import signal

import numpy as np
import pytest

from drake_vrb.apps.cli import main as cli_main
from drake_vrb.monitoring.clearance import obstacle_surface_distances
from drake_vrb.monitoring.visualizer import static_html_commands
from drake_vrb.scenario import PlantKind, load_scenario
from drake_vrb.simulation import exit_code, run_simulation

REPO = pathlib.Path(__file__).resolve().parent.parent
OUTPUTS = ("replay.html", "log.npz", "summary.json", "obstacle_distances.png",
           "min_separation.png", "tracking_error.png", "top_view.png", "safety.png")


def recompute(log):
    """Summary figures from log.npz by brute force, independent of drake_vrb.monitoring."""
    positions, radius = log["positions"], float(log["quad_radius"])
    clearance = np.inf
    for x, y, r in log["obstacles"]:
        clearance = min(clearance, float((np.hypot(positions[..., 0] - x, positions[..., 1] - y) - r).min() - radius))
    diff = positions[:, :, None, :] - positions[:, None, :, :]
    distance = np.linalg.norm(diff, axis=-1)
    distance[:, np.arange(positions.shape[1]), np.arange(positions.shape[1])] = np.inf
    error = np.linalg.norm(positions - log["reference_positions"], axis=-1).reshape(-1)
    estimation = np.linalg.norm(log["estimated_positions"] - positions, axis=-1).reshape(-1)
    return {"min_obstacle_clearance": clearance, "min_separation": float(distance.min()),
            "rms_tracking_error": float(np.sqrt(np.mean(error ** 2))),
            # the 99.9th percentile by sorting (linear interpolation between order statistics)
            "tracking_error_p999": float(np.interp(0.999 * (error.size - 1), np.arange(error.size), np.sort(error))),
            "rms_estimation_error": float(np.sqrt(np.mean(estimation ** 2)))}


def check_outputs(out_dir, num_quads):
    for name in OUTPUTS:
        assert (out_dir / name).stat().st_size > 0, name
    summary = json.loads((out_dir / "summary.json").read_text())
    with np.load(out_dir / "log.npz") as data:
        log = dict(data)
    assert log["positions"].shape[1:] == (num_quads, 3)
    assert log["reference_positions"].shape == log["positions"].shape
    assert log["vrb_position"].shape == (len(log["t"]), 3)
    for key, value in recompute(log).items():
        if np.isfinite(value):
            assert np.isclose(summary[key], value, rtol=1e-9, atol=1e-12), key
    return summary, log


@pytest.fixture(scope="module")
def exp2(tmp_path_factory):
    out = tmp_path_factory.mktemp("exp2")
    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")
    return run_simulation(scenario, out, progress=False), out


@pytest.mark.slow
def test_exp2_passes_both_obstacles_without_collision(exp2):
    summary, out = exp2
    summary_file, log = check_outputs(out, 5)
    assert summary_file["collisions"] == summary_file["monitor_collisions"] == 0
    assert summary["min_obstacle_clearance"] > 0
    # The formation really was deformed by the obstacles (Fig. 9): quads came close to them and
    # left their slots by decimetres; after the obstacles the swarm relaxed back onto the
    # Trapezoid (local positions = slots to 1 cm).
    distances = obstacle_surface_distances(log["positions"], log["obstacles"])
    assert distances.min() < 0.8                  # measured 0.71 m (centre to surface)
    slots = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml").library["Trapezoid"].positions
    local = log["positions"] - log["vrb_position"][:, None, :]  # the VRB does not rotate here
    deformation = np.linalg.norm(local - slots, axis=-1)
    assert deformation.max() > 0.3
    assert deformation[-1].max() < 0.01
    assert summary["rms_tracking_error"] < 0.05
    assert not summary["interrupted"]


def replay_quads(html):
    """Indices of the quads that the replay draws (Meshcat's commands are base64 in the page):
    in full geometry, or as the points of every cloud snapshot (the cloud view)."""
    objects = {c["path"]: c["object"] for c in static_html_commands(html) if c["type"] == "set_object"}
    full = {int(m.group(1)) for path in objects for m in [re.search(r"/quads/(\d+)/", path)] if m}
    clouds = [obj["geometries"][0]["data"]["attributes"]["position"]["array"].data
              for path, obj in objects.items() if "/cloud_snapshots/" in path]
    assert not (full and clouds)
    sizes = {len(data) // 12 for data in clouds}  # float32 xyz
    assert len(sizes) <= 1
    return full or set(range(sizes.pop() if sizes else 0))


def test_replay_is_self_contained_and_holds_every_quad(exp2):
    html = (exp2[1] / "replay.html").read_text()
    assert not re.search(r"<script[^>]+src=[\"']https?://", html)
    assert replay_quads(html) == set(range(5))


@pytest.mark.slow
def test_exp1_formation_switches(tmp_path):
    scenario = load_scenario(REPO / "diagrams" / "paper_exp1_five_quads.yaml")
    summary = run_simulation(scenario, tmp_path, progress=False)
    _, log = check_outputs(tmp_path, 5)
    assert summary["collisions"] == 0
    assert summary["formation_requests_accepted"] == 3
    # Fig. 8: after each transformation the quads fly its formation (local positions equal the
    # slots that the planner assigned, to 1 cm) -- Line while it rotates in place (d), Pentagon
    # (f), and the 3-D Pyramid while it rotates (h).
    for name, t in (("Line", 7.0), ("Line", 12.0), ("Pentagon", 19.5), ("Pyramid", 30.0)):
        k = np.searchsorted(log["t"], t)
        assert log["formation_index"][k] == scenario.library.index(name)
        yaw = log["vrb_yaw"][k]
        rotation = np.array([[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]])
        local = (log["positions"][k] - log["vrb_position"][k]) @ rotation
        slots = scenario.library[name].positions[log["slot_assignment"][k]]
        assert np.abs(local - slots).max() < 0.01, (name, t)
    assert np.ptp(log["vrb_yaw"]) > 2.0  # it did rotate in place


@pytest.mark.slow
def test_200_quads_fly_m_s_l_past_both_cylinders(tmp_path):
    """The README's main job, in full: 50 s, both cylinders, both formation switches."""
    scenario = load_scenario(REPO / "diagrams" / "paper_200_msl.yaml")
    summary = run_simulation(scenario, tmp_path, progress=False)
    _, log = check_outputs(tmp_path, 200)
    assert summary["collisions"] == 0
    # the safety layer's guarantee on the references, and the flown quads within tracking of it
    safety = summary["safety"]
    assert safety["violations"] == 0
    assert safety["min_obstacle_certificate"] >= 0 and safety["min_pair_certificate"] >= 0
    assert summary["min_obstacle_clearance"] > 0.05 and summary["min_separation"] > 0.55
    assert summary["formation_requests_accepted"] == 2
    assert [scenario.library.names[int(i)] for i in log["formation_index"][[0, -1]]] == ["M", "L"]
    # The letters really met the cylinders: some quad centre came within 2 m of a surface.
    assert obstacle_surface_distances(log["positions"], log["obstacles"]).min() < 2.0
    assert replay_quads((tmp_path / "replay.html").read_text()) == set(range(200))


@pytest.mark.slow
def test_swarm_plant_and_drake_plants_fly_the_same(tmp_path):
    logs = {}
    for plant in ("swarm", "drake"):
        scenario = load_scenario(REPO / "diagrams" / "paper_exp1_five_quads.yaml")
        scenario = dataclasses.replace(scenario, plant=PlantKind(plant))
        run_simulation(scenario, tmp_path / plant, duration=3.0, progress=False)
        with np.load(tmp_path / plant / "log.npz") as data:
            logs[plant] = data["positions"]
    assert np.abs(logs["swarm"] - logs["drake"]).max() < 1e-6


def test_cli_simulate_writes_outputs(tmp_path, capsys):
    assert cli_main(["simulate", str(REPO / "diagrams" / "paper_exp2_obstacles.yaml"),
                     "--duration", "0.5", "--out", str(tmp_path), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "real time" in printed
    size = (tmp_path / "replay.html").stat().st_size / 1e6
    assert f"replay (full view): {size:.1f} MB" in printed
    check_outputs(tmp_path, 5)


def test_cli_simulate_in_an_environment_logs_truth_estimate_and_reference(tmp_path, capsys):
    """``--environment outdoor_gps`` (the obstacle experiment started 3 m up: the tracking tube
    keeps references 1.75 m off the ground there): the log holds the true positions, the
    estimates and the references as plain arrays, the summary the tracking error's RMS and
    99.9th percentile (recomputed from the log), the environment flown and the tube; the
    estimate is off the truth by GNSS-sized errors."""
    source = REPO / "diagrams" / "paper_exp2_obstacles.yaml"
    raised = tmp_path / "raised.yaml"
    raised.write_text(source.read_text().replace("position: [-6.0, 0.0, 1.5]", "position: [-6.0, 0.0, 3.0]")
                      .replace("../formations/", f"{REPO / 'formations'}/"))
    out = tmp_path / "out"
    assert cli_main(["simulate", str(raised), "--environment", "outdoor_gps", "--duration", "1.0", "--out", str(out),
                     "--no-progress", "--no-replay"]) == 0
    tmp_path = out
    assert "environment outdoor_gps" in capsys.readouterr().out
    summary = json.loads((tmp_path / "summary.json").read_text())
    with np.load(tmp_path / "log.npz") as data:
        log = dict(data)
    for key, value in recompute(log).items():
        if np.isfinite(value):
            assert np.isclose(summary[key], value, rtol=1e-9, atol=1e-12), key
    assert log["estimated_positions"].shape == log["positions"].shape == log["reference_positions"].shape
    assert 0.01 < summary["rms_estimation_error"] < 0.6
    assert summary["tracking_error_p999"] >= summary["rms_tracking_error"] > 0.005
    assert summary["environment"]["preset"] == "outdoor_gps" and summary["environment"]["figures"]["wind"]["mean"]
    assert summary["formation_scale"] > 1.0 and summary["tube"]["separation"] > 0.6 and summary["tube"]["held"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGHUP], ids=lambda s: s.name)
def test_a_stop_signal_ends_the_run_at_the_next_step_and_everything_is_written(tmp_path, signum, monkeypatch):
    from drake_vrb.monitoring import interrupts
    from drake_vrb.operator_input.scripted import ScriptedOperator

    monkeypatch.setattr(interrupts, "detach_from_terminal", lambda: None)  # keep pytest's console
    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")

    class Signalling(ScriptedOperator):
        """The scripted operator, which sends the signal to its own process at t = 1 s."""

        sent = None

        def _calc_command(self, context, output):
            if context.get_time() >= 1.0 and self.sent is None:
                self.sent = context.get_time()
                os.kill(os.getpid(), signum)
            super()._calc_command(context, output)

    source = Signalling(scenario.config.operator, scenario.library.names)
    before = signal.getsignal(signum)
    summary = run_simulation(scenario, tmp_path, operator_source=source, progress=False)
    assert signal.getsignal(signum) is before  # the run's handler is gone
    assert summary["interrupted"] and summary["stop_signal"] == signum.name and summary["error"] is None
    # The step after the signal, not the end of the 0.25 s chunk of AdvanceTo.
    assert source.sent <= summary["simulated_time"] <= source.sent + 2 * scenario.config.rates.controller
    assert exit_code(summary) == 128 + signum
    check_outputs(tmp_path, 5)


def test_a_second_signal_quits_without_waiting_and_leaves_no_partial_file(tmp_path, monkeypatch):
    """SIGTERM at t = 0.5 s stops the run; a second one while the replay is being written quits
    at once: what was written before is complete, the replay is absent (no partial file)."""
    from drake_vrb.monitoring import visualizer as visualizer_module
    from drake_vrb.monitoring.interrupts import RunInterrupted
    from drake_vrb.operator_input.scripted import ScriptedOperator

    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")

    class SignallingOnce(ScriptedOperator):
        def _calc_command(self, context, output):
            if context.get_time() >= 0.5 and not hasattr(self, "sent"):
                self.sent = True
                os.kill(os.getpid(), signal.SIGTERM)
            super()._calc_command(context, output)

    def write_replay_then_signal(meshcat, path):
        pathlib.Path(path).write_text("<html>half a page")
        os.kill(os.getpid(), signal.SIGTERM)
        return pathlib.Path(path)

    monkeypatch.setattr(visualizer_module, "write_static_html", write_replay_then_signal)
    with pytest.raises(RunInterrupted) as raised:
        run_simulation(scenario, tmp_path, progress=False,
                       operator_source=SignallingOnce(scenario.config.operator, scenario.library.names))
    assert raised.value.exit_code == 143
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["stop_signal"] == "SIGTERM" and 0.5 <= summary["simulated_time"] < 0.6
    assert (tmp_path / "log.npz").stat().st_size > 0 and (tmp_path / "top_view.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(OUTPUTS) - {"replay.html"})


@pytest.mark.slow
def test_choreographed_vrb_rolls_pitches_and_yaws_the_pyramid(tmp_path):
    from pydrake.math import RollPitchYaw

    scenario = load_scenario(REPO / "diagrams" / "choreography_pyramid.yaml")
    summary = run_simulation(scenario, tmp_path, duration=10.5, progress=False)
    _, log = check_outputs(tmp_path, 5)
    assert summary["collisions"] == 0
    for frame in scenario.config.operator.keyframes[1:4]:
        k = np.searchsorted(log["t"], frame.time)
        np.testing.assert_allclose(log["vrb_euler"][k], frame.euler, atol=1e-9)
    # While rolled and pitched (t = 7 s and 10 s), every quad flies p_v + R_v r of its Pyramid
    # slot (Prop. 1 with full SO(3) attitude), to within the controller's tracking error.
    pyramid = scenario.library["Pyramid"].positions
    for t in (7.0, 10.0):
        k = np.searchsorted(log["t"], t)
        rotation = RollPitchYaw(log["vrb_euler"][k]).ToRotationMatrix().matrix()
        expected = log["vrb_position"][k] + pyramid[log["slot_assignment"][k]] @ rotation.T
        assert np.abs(log["positions"][k] - expected).max() < 0.01


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # the overflow is the point
def test_a_diverging_flight_stops_with_a_clear_error_and_keeps_its_log(tmp_path):
    """Attitude gains far too stiff for the 1/128 s control period (natural frequency 316 rad/s,
    the sampled loop is unstable) make the flight diverge: the run stops, says so, and still
    writes the log up to the last finite sample."""
    from drake_vrb.quadrotor.se3 import ControllerGains

    scenario = load_scenario(REPO / "diagrams" / "paper_exp2_obstacles.yaml")
    scenario.config.controller = ControllerGains(kR=[1e5] * 3, kw=[600.0] * 3)
    summary = run_simulation(scenario, tmp_path, duration=6.0, progress=False)
    assert summary["interrupted"] and "not finite" in summary["error"]
    with np.load(tmp_path / "log.npz") as data:
        assert len(data["t"]) > 0 and np.all(np.isfinite(data["positions"]))
    assert (tmp_path / "replay.html").exists() and (tmp_path / "top_view.png").exists()
