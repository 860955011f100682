"""End to end: live operator sources in the swarm diagram move the VRB in the commanded
direction, switch formation, brake to a hover when the input stops, and a recorded session
replays exactly through ``drake-vrb simulate``."""

import argparse
import math
import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_vrb.apps import teleop
from drake_vrb.diagram import build_swarm_diagram, initialize_context
from drake_vrb.operator_input import live, live_mavlink, live_meshcat
from drake_vrb.operator_input import scripted as op
from drake_vrb.scenario import load_scenario, shipped_file

H = 1.0 / 64.0
# Documented in docs/teleop.md: after the last valid input the command is neutral within
# stale_timeout + neutral_ramp_time (0.5 + 0.5 s) and, with the default VRB dynamics and stick
# filter, the VRB is below BRAKE_SPEED within BRAKE_TIME of the last sample (measured from
# 0.8 m/s: 3.9 s).
BRAKE_TIME = 4.5
BRAKE_SPEED = 0.02

SCENARIO = f"""
num_quads: 5
formations: {shipped_file('formations/five_quads.yaml')}
initial_formation: Trapezoid
initial_vrb: {{position: [0.0, 0.0, 1.5], yaw: 0.0}}
duration: 10.0
"""


@pytest.fixture(scope="module")
def scenario_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("scenario") / "free_space.yaml"
    path.write_text(SCENARIO)
    return path


@pytest.fixture(scope="module")
def scenario(scenario_file):
    return load_scenario(scenario_file)


def fly(scenario, source, duration, extra_systems=()):
    """Simulate the swarm diagram with ``source`` headless, sampling every 1/32 s the exported
    ``vrb_jet`` and ``formation_index`` and the source's own ports; returns arrays."""
    builder = DiagramBuilder()
    swarm = builder.AddNamedSystem("swarm", build_swarm_diagram(scenario, operator_source=source))
    for system in extra_systems:
        builder.AddSystem(system)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    initialize_context(swarm, context, scenario)  # the ROOT context
    simulator.Initialize()
    swarm_context = swarm.GetMyContextFromRoot(context)
    source_context = source.GetMyContextFromRoot(context)
    rows = {name: [] for name in ("t", "vrb_jet", "formation_index", "status", "command")}
    for k in range(int(round(duration * 32)) + 1):
        simulator.AdvanceTo(k / 32)
        rows["t"].append(context.get_time())
        rows["vrb_jet"].append(swarm.GetOutputPort("vrb_jet").Eval(swarm_context).copy())
        rows["formation_index"].append(swarm.GetOutputPort("formation_index").Eval(swarm_context).copy())
        rows["status"].append(source.GetOutputPort("input_status").Eval(source_context).copy())
        rows["command"].append(source.GetOutputPort("operator_command").Eval(source_context).copy())
    out = {name: np.array(values) for name, values in rows.items()}
    vrb = out["vrb_jet"].reshape(-1, 2, 5, 3)
    out["position"], out["velocity"], out["yaw"] = vrb[:, 0, 0], vrb[:, 0, 1], vrb[:, 1, 0, 2]
    return out


def test_cli_arguments_and_source_factory(scenario, free_udp_port):
    parser = argparse.ArgumentParser()
    teleop.add_arguments(parser)
    args = parser.parse_args(["s.yaml", "--input", "mavlink", "--mavlink-endpoint", "udpin:127.0.0.1:1",
                              "--stale-timeout", "0.25", "--duration", "3"])
    assert (args.input, str(args.mavlink_endpoint), args.stale_timeout, args.duration) == \
        ("mavlink", "udpin:127.0.0.1:1", 0.25, 3.0)
    with pytest.raises(ValueError, match="--input gamepad needs a Meshcat"):
        teleop.make_source("gamepad", scenario)
    source = teleop.make_source("mavlink", scenario, mavlink_endpoint=f"udpin:127.0.0.1:{free_udp_port}",
                                stale_timeout=0.25)
    assert source.period == scenario.config.rates.planning and source.stale_timeout == 0.25
    assert source.formation_buttons == list(range(len(scenario.library.names)))
    source.close()


def test_pygame_joystick_flies_the_vrb_and_switches_formation(scenario, virtual_joystick):
    stick = virtual_joystick()
    try:
        source = teleop.make_source("joystick", scenario, joystick_device="virtual",
                                    joystick_mapping="extreme3dpro")
        stick.axis(1, -0.8)  # stick forward -> pitch forward
        stick.axis(0, 0.6)   # stick right -> roll right
        stick.button(3, True)  # button "4" -> formation 1
        line = scenario.library.names.index("Line")
        assert source.formation_for_button(3) == line
        log = fly(scenario, source, 2.0)
    finally:
        stick.detach()
    displacement = log["position"][-1] - log["position"][0]
    assert displacement[0] > 0.3 and displacement[1] < -0.2  # forward (+x) and right (-y)
    assert abs(displacement[2]) < 1e-9
    assert log["formation_index"][-1, 0] == line and log["formation_index"][0, 0] != line


def test_meshcat_gamepad_flies_the_vrb_and_switches_formation(scenario, meshcat, inject_gamepad):
    source = live_meshcat.MeshcatGamepadSource(meshcat, scenario.library.names, require_connection=False,
                                               period=scenario.config.rates.planning)
    buttons = [0.0] * 17
    buttons[2] = 1.0  # X -> formation 2
    inject_gamepad(meshcat, [-0.7, -0.5, 0.0, -0.9], buttons)  # yaw left, climb, forward
    log = fly(scenario, source, 2.0)
    source.close()
    displacement = log["position"][-1] - log["position"][0]
    assert displacement[0] > 0.3 and displacement[2] > 0.1
    assert log["yaw"][-1] > 0.2  # counter-clockwise = yaw left
    assert log["formation_index"][-1, 0] == 2


def test_live_view_shows_the_pilot_the_input_and_its_loss(scenario, inject_gamepad):
    """The swarm diagram wires the live source's input_status and the stick filter into the
    viewer: status lines, the commanded-velocity arrow, and the warning when the pad is gone."""
    import msgpack
    from pydrake.geometry import Meshcat, MeshcatParams

    meshcat = Meshcat(MeshcatParams(host="127.0.0.1", port=0))
    source = live_meshcat.MeshcatGamepadSource(meshcat, scenario.library.names, require_connection=False,
                                               period=scenario.config.rates.planning)
    inject_gamepad(meshcat, [0.0, 0.0, 0.0, -0.9], [0.0] * 17)  # forward
    diagram = build_swarm_diagram(scenario, meshcat=meshcat, operator_source=source)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    initialize_context(diagram, context, scenario)
    diagram.GetSubsystemByName("visualizer").clock = context.get_time  # labels at 2 Hz of sim time
    simulator.AdvanceTo(1.0)
    names = meshcat.GetButtonNames()
    assert "Input: live" in names and "Formation: Trapezoid" in names
    assert any(name.startswith("VRB ") and "command 0.9 m/s" in name for name in names)
    assert msgpack.unpackb(meshcat._GetPackedProperty("drake_vrb/vrb/command", "visible"))["value"] is True
    inject_gamepad(meshcat, None, None)  # unplugged
    simulator.AdvanceTo(2.0)
    assert any(name.startswith("INPUT STALE") for name in meshcat.GetButtonNames())
    top = msgpack.unpackb(meshcat._GetPackedProperty("/Background/<object>", "top_color"))["value"]
    assert top[0] > 0.9 and top[2] < 0.6
    source.close()


class GroundStation(LeafSystem):
    """Test peer: streams MANUAL_CONTROL over loopback at each tick while t < stop_time (in a
    publish, which Drake runs before the discrete updates at the same time)."""

    def __init__(self, port, stop_time, x=800, buttons_at=None):
        super().__init__()
        mavutil = live_mavlink.import_mavutil()
        self.connection = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        self.stop_time, self.x, self.buttons_at = stop_time, x, buttons_at
        self.DeclarePeriodicPublishEvent(H, 0.0, self._send)

    def _send(self, context):
        t = context.get_time()
        if t < self.stop_time:
            buttons = 0b10 if self.buttons_at is not None and t >= self.buttons_at else 0
            self.connection.mav.manual_control_send(1, self.x, 0, 500, 0, buttons)
            time.sleep(0.0005)  # let the loopback datagram land before the source polls


def test_mavlink_stream_moves_the_vrb_and_silence_brakes_it_to_hover(scenario, free_udp_port):
    port = free_udp_port
    source = teleop.make_source("mavlink", scenario, mavlink_endpoint=f"udpin:127.0.0.1:{port}")
    stop = 2.5  # full stick until then: close to the top speed e1/a = 1 m/s
    station = GroundStation(port, stop, x=1000, buttons_at=1.0)
    log = fly(scenario, source, stop + BRAKE_TIME, extra_systems=[station])
    source.close()
    t, speed = log["t"], np.linalg.norm(log["velocity"], axis=1)
    streaming = t <= stop
    assert log["velocity"][np.searchsorted(t, stop), 0] > 0.8  # forward (+x), near top speed
    assert log["formation_index"][-1, 0] == 1  # bit 1 pressed at t = 1 s
    assert np.all(log["status"][streaming & (t > 0.1), 0] == 1)
    # Stale within stale_timeout (+ one tick) of the last message, neutral after the ramp.
    stale = t > stop + source.stale_timeout + 2 * H
    assert np.all(log["status"][stale, 0] == 0)
    neutral = t > stop + source.stale_timeout + source.neutral_ramp_time + 2 * H
    assert np.all(log["command"][neutral] == 0)
    # The VRB brakes smoothly to a hover: speed decreases monotonically once the command is
    # neutral and is below BRAKE_SPEED within BRAKE_TIME of the last message.
    assert np.all(np.diff(speed[neutral]) <= 1e-12)
    assert speed[-1] < BRAKE_SPEED, f"VRB speed {speed[-1]:.4f} m/s after {BRAKE_TIME} s"
    acceleration = np.abs(np.diff(log["velocity"][:, 0])) * 32
    assert acceleration.max() < 2.0  # no jolt at the dropout (m/s^2)


class SyntheticStick(live.LiveOperatorSource):
    """A live source whose 'device' is a deterministic function of the poll time: sweeps, a
    dropout longer than stale_timeout, and two formation presses."""

    @staticmethod
    def device(t):
        return np.round([0.5 * math.sin(0.7 * t), 0.6 * math.cos(0.3 * t), 0.3 * math.sin(t),
                         0.2 * math.sin(1.3 * t)], 3)

    def _poll(self, t):
        if 1.0 <= t < 1.8:
            return live.PollResult()  # device silent
        k = round(t / self.period)
        pressed = [1] if k == round(0.3 / self.period) else [3] if k == round(2.0 / self.period) else []
        return live.PollResult(command=self.device(t), pressed=pressed)


@pytest.mark.slow
def test_recorded_session_replays_exactly_with_simulate(scenario, tmp_path):
    from drake_vrb.apps import cli

    source = SyntheticStick(scenario.library.names, period=scenario.config.rates.planning)
    summary = teleop.run_teleop(scenario, source, tmp_path / "live", duration=3.0, realtime=False,
                                progress=False)
    assert summary["formation_requests_sent"] == 2 and summary["simulated_time"] == 3.0
    script = op.load_operator_yaml(tmp_path / "live" / "operator.yaml")
    # The recorded commands are the device's, set at the ticks that polled them (before the
    # dropout at 1 s, when the command follows the device tick by tick).
    recorded = np.array(script.joystick)
    live_rows = recorded[(recorded[:, 0] > 0) & (recorded[:, 0] < 1.0)]
    assert len(live_rows) > 30
    for t, *command in live_rows:
        np.testing.assert_array_equal(command, SyntheticStick.device(t))
    assert cli.main(["simulate", str(tmp_path / "live" / "scenario.yaml"), "--out",
                     str(tmp_path / "replay"), "--no-progress"]) == 0
    live = np.load(tmp_path / "live" / "log.npz")
    replay = np.load(tmp_path / "replay" / "log.npz")
    for key in ("vrb_position", "vrb_yaw", "positions", "reference_positions", "formation_index"):
        np.testing.assert_array_equal(live[key], replay[key], err_msg=key)
    assert np.ptp(live["vrb_position"][:, 0]) > 0.2 and len(np.unique(live["formation_index"])) == 3


def test_mavlink_session_counters_in_summary_match_the_console(scenario_file, tmp_path, free_udp_port, capsys):
    """Two ground stations, a spoofed swarm id, out-of-range sticks and garbage: every rejection
    is counted by reason, and summary.json holds exactly what the console says."""
    import json
    import re
    import socket
    import threading

    from drake_vrb.apps import cli

    mavutil = live_mavlink.import_mavutil()
    senders = {system: mavutil.mavlink_connection(f"udpout:127.0.0.1:{free_udp_port}", source_system=system)
               for system in (255, 200, 1)}
    stop = threading.Event()

    def stream():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            k = 0
            while not stop.is_set():
                senders[255].mav.manual_control_send(1, 800, 0, 500, 0, 0)
                senders[200].mav.manual_control_send(1, -800, 0, 500, 0, 0b1)
                if k % 10 == 0:
                    senders[1].mav.manual_control_send(1, 0, 0, 500, 0, 0)  # claims to be the swarm
                    senders[255].mav.manual_control_send(1, 5000, 0, 500, 0, 0)  # out of range
                    raw.sendto(b"\xfd\xff\x00", ("127.0.0.1", free_udp_port))  # garbage
                k += 1
                time.sleep(0.02)

    thread = threading.Thread(target=stream)
    thread.start()
    try:
        code = cli.main(["teleop", str(scenario_file), "--input", "mavlink", "--mavlink-endpoint",
                         f"udpin:127.0.0.1:{free_udp_port}", "--duration", "2", "--out", str(tmp_path),
                         "--no-replay"])
    finally:
        stop.set()
        thread.join()
        for connection in senders.values():
            connection.close()
    out = capsys.readouterr().out
    assert code == 0
    report = json.loads((tmp_path / "summary.json").read_text())["operator_input"]
    line = re.search(r"operator input: (\d+) messages received, (\d+) rejected \((.*)\)", out)
    assert line, out
    assert (int(line.group(1)), int(line.group(2))) == (report["messages_received"], report["rejected"])
    printed = dict((name, int(count)) for name, count in (part.rsplit(" ", 1) for part in line.group(3).split(", ")))
    assert printed == {name: report[name] for name in live_mavlink.REJECTION_REASONS if report[name]}
    assert {"other_sender", "own_system_id", "out_of_range", "malformed"} <= set(printed)
    # the first sender heard owns the session: either ground station (which one's first packet
    # lands first after the socket binds is a race), never the spoofed swarm id
    assert report["owner"]["system_id"] in (255, 200) and report["rejected"] == sum(printed.values())
