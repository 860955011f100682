"""Operator input: scripted operator, live sources (Meshcat gamepad/keyboard, pygame joystick,
MAVLink), input-loss safety, rejection of bad samples and exact replay of a recording."""

import ctypes
import glob
import logging
import math
import os
import socket
import time

import numpy as np
import pytest

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
os.environ.setdefault("MAVLINK20", "1")

import msgpack  # noqa: E402
from pydrake.geometry import Meshcat, MeshcatParams  # noqa: E402
from pydrake.systems.analysis import Simulator  # noqa: E402
from pydrake.systems.framework import DiagramBuilder  # noqa: E402
from pydrake.systems.primitives import LogVectorOutput  # noqa: E402

from drake_vrb import live_sources as live  # noqa: E402
from drake_vrb import operator as op  # noqa: E402
from drake_vrb.live_sources import (  # noqa: E402
    EXTREME_3D_PRO, LiveOperatorSource, MavlinkManualControlSource, MeshcatGamepadSource,
    MeshcatKeyboardSource, PollResult, PygameJoystickSource, apply_deadzone,
    manual_control_to_command, ramp_toward_neutral, rising_edges)
from drake_vrb.operator import (  # noqa: E402
    FormationRequest, OperatorScript, OperatorScriptError, ScriptedOperator, VrbKeyframe,
    formation_request_at, sample_joystick, validate_operator_script)

FORMATIONS = ["Trapezoid", "Line", "Pentagon", "Pyramid"]
H = live.DEFAULT_PERIOD


# ---------------------------------------------------------------------------- validation

@pytest.mark.parametrize("script, key", [
    (OperatorScript(interpolation="cubic"), "operator.interpolation"),
    (OperatorScript(joystick=[[0.0, 0, 0, 0]]), "operator.joystick[0]"),
    (OperatorScript(joystick=[[0.0, 0, 0, 0, 0], [0.0, 0, 0, 0, 0]]), "operator.joystick[1]"),
    (OperatorScript(joystick=[[0.0, 0, 1.5, 0, 0]]), "operator.joystick[0]: pitch=1.5"),
    (OperatorScript(joystick=[[0.0, 0, 0, math.nan, 0]]), "operator.joystick[0]: non-finite"),
    (OperatorScript(formation_requests=[FormationRequest(1.0, "Hexagon")]),
     "operator.formation_requests[0].formation"),
    (OperatorScript(formation_requests=[FormationRequest(2.0, "Line"), FormationRequest(1.0, "Line")]),
     "operator.formation_requests[1].time"),
    (OperatorScript(keyframes=[VrbKeyframe(1.0), VrbKeyframe(1.0)]), "operator.keyframes[1].time"),
    (OperatorScript(keyframes=[VrbKeyframe(0.0, position=[0, 0])]), "operator.keyframes[0].position"),
    (OperatorScript(formation_buttons=[1, 1]), "operator.formation_buttons"),
    (OperatorScript(formation_buttons=[0, 1, 2, 3, 4]), "operator.formation_buttons"),
])
def test_validation_names_the_key(script, key):
    with pytest.raises(OperatorScriptError, match=key.replace("[", r"\[").replace("]", r"\]")):
        validate_operator_script(script, FORMATIONS)


def test_validate_method_keys_are_relative_and_valid_script_passes():
    with pytest.raises(ValueError, match=r"^joystick\[1\]"):
        OperatorScript(joystick=[[1.0, 0, 0, 0, 0], [0.5, 0, 0, 0, 0]]).validate()
    script = OperatorScript(joystick=[[0.0, 0, 0, 0, 0], [1.0, -1, 1, 0.5, 0]],
                            formation_requests=[FormationRequest(1.0, "Line")])
    assert script.validate(FORMATIONS) is script


def test_yaml_round_trip_of_a_scenario_section():
    from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
    script = OperatorScript(joystick=[[0.0, 0.1 + 0.2, -1 / 3, 32767 / 32768, 0.0]],
                            interpolation="linear",
                            formation_requests=[FormationRequest(0.3, "Line")],
                            keyframes=[VrbKeyframe(1.0, [1, 2, 3], [0, 0, 0.5])])
    loaded = yaml_load_typed(schema=OperatorScript, data=yaml_dump_typed(script))
    assert loaded == script


# ---------------------------------------------------------------------------- pure functions

def test_hold_is_a_zero_order_hold_that_takes_effect_after_the_sample_time():
    samples = np.array([[0.0, 0.1, 0, 0, 0], [1.0, 0.5, 0, 0, 0], [2.0, -0.5, 0, 0, 0]])
    t = np.array([-1.0, 0.0, 0.5, 1.0, 1.0 + 1e-9, 1.999, 2.0, 2.5, 10.0])
    roll = sample_joystick(samples, t, "hold")[:, 0]
    np.testing.assert_array_equal(roll, [0.1, 0.1, 0.1, 0.1, 0.5, 0.5, 0.5, -0.5, -0.5])
    linear = sample_joystick(samples, [0.5, 1.5, 3.0], "linear")[:, 0]
    np.testing.assert_allclose(linear, [0.3, 0.0, -0.5])
    np.testing.assert_array_equal(sample_joystick(np.zeros((0, 5)), 1.0), np.zeros(4))
    with pytest.raises(ValueError, match="interpolation"):
        sample_joystick(samples, 0.0, "spline")


def test_formation_request_counts_requests_strictly_before_t():
    times, indices = np.array([1.0, 1.0, 2.0]), np.array([1, 2, 3])
    np.testing.assert_array_equal(formation_request_at(times, indices, 1.0), [0, -1])
    np.testing.assert_array_equal(formation_request_at(times, indices, 1.5), [2, 2])
    np.testing.assert_array_equal(formation_request_at(times, indices, 3.0), [3, 3])


def test_deadzone_is_continuous_and_reaches_full_scale():
    x = np.array([-1.0, -0.05, -0.0500001, 0.0, 0.04, 0.05, 0.0500001, 0.5, 1.0])
    y = apply_deadzone(x, 0.05)
    np.testing.assert_allclose(y[[0, -1]], [-1.0, 1.0])
    np.testing.assert_array_equal(y[[1, 3, 4, 5]], 0.0)
    assert abs(y[2]) < 1e-6 and abs(y[6]) < 1e-6  # continuous at the edge
    np.testing.assert_allclose(y[7], 0.45 / 0.95)
    with pytest.raises(ValueError, match="deadzone"):
        apply_deadzone(x, 1.0)


def test_ramp_toward_neutral_reaches_zero_in_ramp_time_without_overshoot():
    c = np.array([1.0, -0.5, 0.0, 0.25])
    steps = 0
    while np.any(c != 0):
        new = ramp_toward_neutral(c, H, 0.5)
        assert np.all(np.abs(new) <= np.abs(c)) and np.all(new * c >= 0)
        c, steps = new, steps + 1
    assert steps == round(0.5 / H)


def test_manual_control_mapping_signs_ranges_and_invalid_axis_marker():
    command, ok = manual_control_to_command(1000, -500, 1000, 250)  # forward, left, full up, yaw right
    assert ok
    np.testing.assert_allclose(command, [-0.5, 1.0, -0.25, 1.0])
    command, ok = manual_control_to_command(0, 0, 500, 0)
    assert ok and np.all(command == 0)  # QGC's centre throttle = hold altitude
    command, ok = manual_control_to_command(32767, 32767, 32767, 32767)
    assert ok and np.all(command == 0)  # INT16_MAX = axis not provided
    assert not manual_control_to_command(1001, 0, 500, 0)[1]
    assert not manual_control_to_command(0, 0, -1, 0)[1]  # QGC throttle is 0..1000
    assert manual_control_to_command(0, 0, -1000, 0, "-1000..1000") == (pytest.approx([0, 0, 0, -1]), True)


def test_rising_edges():
    assert rising_edges(0b0000, 0b0101) == [0, 2]
    assert rising_edges(0b0101, 0b0111) == [1]
    assert rising_edges(0b0111, 0b0001) == []


def test_axis_mappings_follow_the_operator_convention():
    # Extreme 3D Pro: stick right, stick forward (y negative), twist right, slider toward "+".
    np.testing.assert_allclose(EXTREME_3D_PRO.command([0.5, -0.5, 0.5, -1.0]), [0.5, 0.5, -0.5, 1.0])
    # W3C gamepad: left stick up (y negative) = climb, right stick up = forward.
    np.testing.assert_allclose(live.W3C_STANDARD_GAMEPAD.command([0.0, -1.0, 1.0, -0.5]), [1.0, 0.5, 0.0, 1.0])


# ---------------------------------------------------------------------------- scripted operator

def test_scripted_operator_ports():
    script = OperatorScript(joystick=[[0.0, 0, 0, 0, 0], [1.0, 0.5, -0.5, 0.25, 1.0]],
                            formation_requests=[FormationRequest(2.0, "Pyramid")])
    system = ScriptedOperator(script, FORMATIONS)
    context = system.CreateDefaultContext()
    context.SetTime(1.5)
    np.testing.assert_array_equal(system.GetOutputPort("operator_command").Eval(context), [0.5, -0.5, 0.25, 1.0])
    np.testing.assert_array_equal(system.GetOutputPort("formation_request").Eval(context), [0, -1])
    context.SetTime(2.5)
    np.testing.assert_array_equal(system.GetOutputPort("formation_request").Eval(context), [1, 3])
    with pytest.raises(OperatorScriptError, match="formation"):
        ScriptedOperator(OperatorScript(formation_requests=[FormationRequest(1.0, "M")]), FORMATIONS)


# ---------------------------------------------------------------------------- live-source core

class FakeDevice(LiveOperatorSource):
    """Polls a Python-side "device" so the base class can be tested without hardware."""

    def __init__(self, **kwargs):
        self.value = None  # command or None (silent)
        self.valid = True
        self.presses = []
        super().__init__(FORMATIONS, **kwargs)

    def _poll(self, t):
        pressed, self.presses = self.presses, []
        if self.value is None:
            return PollResult(pressed=pressed)
        return PollResult(command=np.array(self.value, dtype=float), valid=self.valid,
                          new_rejects=0 if self.valid else 1, pressed=pressed)


def started(source):
    """A Simulator of the source alone, initialized; and its mutable context."""
    simulator = Simulator(source)
    simulator.Initialize()
    return simulator, simulator.get_mutable_context()


def ports(source, context):
    return (source.GetOutputPort("operator_command").Eval(context).copy(),
            source.GetOutputPort("formation_request").Eval(context).copy(),
            source.GetOutputPort("input_status").Eval(context).copy())


def test_stale_input_ramps_to_neutral_once_logged_and_resumes(caplog):
    source = FakeDevice(stale_timeout=0.5, neutral_ramp_time=0.5)
    simulator, context = started(source)
    source.value = [1.0, -1.0, 0.5, 0.25]
    simulator.AdvanceTo(1.0)
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, source.value)
    # AdvanceTo(1.0) ends before the update at t = 1.0: the last poll was at 1 - H.
    assert status[0] == 1 and status[1] == H and status[2] == 0
    source.value = None  # unplugged
    caplog.set_level(logging.WARNING, logger="drake_vrb.live_sources")
    simulator.AdvanceTo(1.5)  # within stale_timeout: holds the last valid sample
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, [1.0, -1.0, 0.5, 0.25])
    assert status[0] == 1 and status[1] == pytest.approx(0.5 + H)
    simulator.AdvanceTo(1.5 + 0.25)  # ramping: half way for a full deflection
    command, _, status = ports(source, context)
    assert status[0] == 0
    np.testing.assert_allclose(command, [0.5, -0.5, 0.0, 0.0], atol=1e-12)  # 16 ticks of 1/32
    simulator.AdvanceTo(1.0 + 0.5 + 0.5 + H)  # stale_timeout + ramp time (+ one tick)
    command, _, _ = ports(source, context)
    np.testing.assert_array_equal(command, 0.0)
    simulator.AdvanceTo(3.0)
    stale_messages = [r for r in caplog.records if "ramp to neutral" in r.getMessage()]
    assert len(stale_messages) == 1
    source.value = [0.0, 0.5, 0.0, 0.0]
    simulator.AdvanceTo(3.0 + H)
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, [0.0, 0.5, 0.0, 0.0])
    assert status[0] == 1
    assert any("resumed" in r.getMessage() for r in caplog.records)


def test_rejected_samples_are_counted_and_never_passed_on():
    source = FakeDevice()
    simulator, context = started(source)
    source.value = [0.25, 0, 0, 0]
    simulator.AdvanceTo(0.25)
    source.value, source.valid = [math.nan, 0, 0, 0], False
    simulator.AdvanceTo(0.25 + 4 * H)
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, [0.25, 0, 0, 0])
    assert status[2] == 4
    # A subclass returning an out-of-range command as "valid" is caught by the base class too.
    source.value, source.valid = [0, 2.0, 0, 0], True
    simulator.AdvanceTo(0.25 + 5 * H)
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, [0.25, 0, 0, 0])
    assert status[2] == 5
    assert all(np.all(np.abs(row[1:]) <= 1) and np.all(np.isfinite(row[1:]))
               for row in source.recording.commands)


def test_button_presses_become_formation_requests():
    source = FakeDevice()
    simulator, context = started(source)
    source.value = [0, 0, 0, 0]
    simulator.AdvanceTo(0.5)
    source.presses = [2]
    simulator.AdvanceTo(0.5 + H)
    _, request, _ = ports(source, context)
    np.testing.assert_array_equal(request, [1, 2])
    source.presses = [1, 3]  # two presses in one tick: one request, the newest wins
    simulator.AdvanceTo(0.5 + 2 * H)
    _, request, _ = ports(source, context)
    np.testing.assert_array_equal(request, [2, 3])
    assert [name for _, name in source.recording.requests] == ["Pentagon", "Pyramid"]


def test_recording_replays_exactly_through_the_joystick_filter(tmp_path):
    """A live session (noisy sticks, a dropout with its neutral ramp, button presses) written
    to operator.yaml and replayed by ScriptedOperator feeds the downstream discrete filter the
    same values: the filtered signals are bit-identical."""
    from drake_vrb.joystick import JoystickFilter

    rng = np.random.default_rng(4)
    source = FakeDevice(stale_timeout=0.25, neutral_ramp_time=0.5)

    def run(operator):
        builder = DiagramBuilder()
        builder.AddSystem(operator)
        flt = builder.AddSystem(JoystickFilter(period=1 / 128))
        builder.Connect(operator.GetOutputPort("operator_command"), flt.get_input_port(0))
        cmd_log = LogVectorOutput(operator.GetOutputPort("operator_command"), builder, 1 / 128)
        req_log = LogVectorOutput(operator.GetOutputPort("formation_request"), builder, 1 / 128)
        flt_log = LogVectorOutput(flt.GetOutputPort("filtered_command"), builder, 1 / 128)
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.Initialize()
        return simulator, diagram, (cmd_log, req_log, flt_log)

    simulator, diagram, logs = run(source)
    t = 0.0
    for k in range(200):
        t += H
        if 60 <= k < 120:
            source.value = None  # a dropout longer than stale_timeout
        else:
            source.value = np.clip(rng.normal(0, 0.4, 4), -1, 1)
        if k in (30, 150):
            source.presses = [k % 4]
        simulator.AdvanceTo(t)
    live = [log.FindLog(simulator.get_context()).data().copy() for log in logs]
    path = tmp_path / "operator.yaml"
    op.write_operator_yaml(source.recorded_script(), path)
    script = op.load_operator_yaml(path)
    assert script.interpolation == "hold" and len(script.formation_requests) == 2
    replay_simulator, _, replay_logs = run(ScriptedOperator(script, FORMATIONS))
    replay_simulator.AdvanceTo(t)
    replay = [log.FindLog(replay_simulator.get_context()).data() for log in replay_logs]
    for a, b in zip(live, replay):
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    assert np.any(live[0] != 0) and live[1][0, -1] == 2  # the test exercised something


# ---------------------------------------------------------------------------- Meshcat

@pytest.fixture(scope="module")
def meshcat():
    params = MeshcatParams()
    params.port = 0
    return Meshcat(params)


def inject_gamepad(meshcat, axes, buttons, index=0):
    pad = {} if axes is None else {"index": index, "button_values": list(buttons), "axes": list(axes)}
    meshcat._InjectWebsocketMessage(msgpack.packb({"type": "gamepad", "name": "", "gamepad": pad}))


def test_meshcat_gamepad_moves_the_command_and_buttons_request_formations(meshcat):
    source = MeshcatGamepadSource(meshcat, FORMATIONS, require_connection=False, deadzone=0.05)
    try:
        simulator, context = started(source)
        # Right stick up-right, left stick up: forward + right + climb; no yaw.
        inject_gamepad(meshcat, [0.0, -0.6, 0.5, -0.8], [0.0] * 16)
        simulator.AdvanceTo(0.25)
        command, request, status = ports(source, context)
        assert command[0] > 0.4 and command[1] > 0.7 and command[2] == 0 and command[3] > 0.5
        np.testing.assert_allclose(command, apply_deadzone([0.5, 0.8, 0.0, 0.6], 0.05))
        assert status[0] == 1 and request[0] == 0
        buttons = [0.0] * 16
        buttons[1] = 1.0  # B -> formation 1 ("Line")
        inject_gamepad(meshcat, [0.0, -0.6, 0.5, -0.8], buttons)
        simulator.AdvanceTo(0.5)
        _, request, _ = ports(source, context)
        np.testing.assert_array_equal(request, [1, 1])
        # Out-of-range and NaN axes: rejected, counted once per message, command held.
        inject_gamepad(meshcat, [0.0, 2.0, 0.0, 0.0], [0.0] * 16)
        simulator.AdvanceTo(0.5 + 4 * H)
        inject_gamepad(meshcat, [math.nan, 0.0, 0.0, 0.0], [0.0] * 16)
        simulator.AdvanceTo(0.5 + 8 * H)
        held, request, status = ports(source, context)
        np.testing.assert_array_equal(held, command)
        assert status[2] == 2 and request[0] == 1
        # Unplugged (the browser sends an empty pad): neutral within stale_timeout + ramp time.
        inject_gamepad(meshcat, None, None)
        simulator.AdvanceTo(0.5 + 8 * H + source.stale_timeout + source.neutral_ramp_time + H)
        command, _, status = ports(source, context)
        np.testing.assert_array_equal(command, 0.0)
        assert status[0] == 0
    finally:
        source.close()


def test_meshcat_keyboard_bindings(meshcat):
    source = MeshcatKeyboardSource(meshcat, FORMATIONS, require_connection=False, step=0.25)

    def press(label, times=1):
        for _ in range(times):
            meshcat._InjectWebsocketMessage(msgpack.packb({"type": "button", "name": label}))

    try:
        simulator, context = started(source)
        press("Forward (W)", 2)
        press("Right (D)")
        press("Yaw right (E)")
        press("Up (R)", 6)  # saturates at full deflection
        simulator.AdvanceTo(0.1)
        command, _, _ = ports(source, context)
        np.testing.assert_array_equal(command, [0.25, 0.5, -0.25, 1.0])
        press("Formation Pentagon (3)")
        simulator.AdvanceTo(0.2)
        _, request, _ = ports(source, context)
        np.testing.assert_array_equal(request, [1, 2])
        press("Hover (Space)")
        simulator.AdvanceTo(0.3)
        command, _, _ = ports(source, context)
        np.testing.assert_array_equal(command, 0.0)
        assert "Formation Line (2)" in meshcat.GetButtonNames()
    finally:
        source.close()
    assert "Forward (W)" not in meshcat.GetButtonNames()


# ---------------------------------------------------------------------------- pygame (SDL2)

class VirtualJoystick:
    """A virtual SDL joystick in pygame's own libSDL2 (SDL_JoystickAttachVirtual via ctypes)."""

    def __init__(self, axes=4, buttons=12):
        pygame = live._init_pygame()
        libdir = os.path.join(os.path.dirname(pygame.__file__), "..", "pygame.libs")
        candidates = glob.glob(os.path.join(libdir, "libSDL2-2*")) or ["libSDL2-2.0.so.0"]
        self.sdl = sdl = ctypes.CDLL(candidates[0])
        sdl.SDL_JoystickAttachVirtual.argtypes = [ctypes.c_int] * 4
        sdl.SDL_JoystickAttachVirtual.restype = ctypes.c_int
        sdl.SDL_JoystickOpen.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickOpen.restype = ctypes.c_void_p
        sdl.SDL_JoystickSetVirtualAxis.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_int16]
        sdl.SDL_JoystickSetVirtualButton.argtypes = [ctypes.c_void_p, ctypes.c_int, ctypes.c_uint8]
        sdl.SDL_JoystickDetachVirtual.argtypes = [ctypes.c_int]
        sdl.SDL_JoystickClose.argtypes = [ctypes.c_void_p]
        self.index = sdl.SDL_JoystickAttachVirtual(0, axes, buttons, 0)  # SDL_JOYSTICK_TYPE_UNKNOWN
        assert self.index >= 0
        self.handle = sdl.SDL_JoystickOpen(self.index)
        pygame.event.pump()

    def axis(self, axis, value):
        self.sdl.SDL_JoystickSetVirtualAxis(self.handle, axis, int(value * 32767))

    def button(self, button, down):
        self.sdl.SDL_JoystickSetVirtualButton(self.handle, button, 1 if down else 0)

    def detach(self):
        self.sdl.SDL_JoystickClose(self.handle)
        self.sdl.SDL_JoystickDetachVirtual(self.index)


def test_pygame_joystick_extreme_3d_pro_mapping_buttons_and_unplug():
    stick = VirtualJoystick()
    try:
        source = PygameJoystickSource(FORMATIONS, device="virtual", mapping="extreme3dpro")
        simulator, context = started(source)
        stick.axis(0, 0.5)    # stick right -> roll right
        stick.axis(1, -0.7)   # stick forward -> pitch forward
        stick.axis(2, 0.3)    # twist right -> yaw right (negative yaw rate)
        stick.axis(3, -0.4)   # slider toward "+" -> climb
        simulator.AdvanceTo(0.25)
        command, request, status = ports(source, context)
        np.testing.assert_allclose(command, apply_deadzone([0.5, 0.7, -0.3, 0.4], 0.05), atol=1e-4)
        assert status[0] == 1 and request[0] == 0
        stick.button(3, True)  # button "4" -> formation 1 ("Line")
        simulator.AdvanceTo(0.25 + H)
        stick.button(3, False)
        simulator.AdvanceTo(0.25 + 2 * H)
        _, request, _ = ports(source, context)
        np.testing.assert_array_equal(request, [1, 1])
        stick.button(0, True)  # the trigger is not a formation button
        simulator.AdvanceTo(0.25 + 3 * H)
        _, request, _ = ports(source, context)
        np.testing.assert_array_equal(request, [1, 1])
    finally:
        stick.detach()
    simulator.AdvanceTo(0.25 + 3 * H + source.stale_timeout + source.neutral_ramp_time + H)
    command, _, status = ports(source, context)
    np.testing.assert_array_equal(command, 0.0)
    assert status[0] == 0


def test_pygame_missing_device_and_mapping_errors():
    with pytest.raises(ValueError, match="no joystick named like 'no-such-stick'"):
        PygameJoystickSource(FORMATIONS, device="no-such-stick")
    with pytest.raises(ValueError, match="mapping"):
        PygameJoystickSource(FORMATIONS, mapping="xbox360")


# ---------------------------------------------------------------------------- MAVLink

def free_udp_port():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_mavlink_manual_control_moves_goes_stale_and_returns_to_neutral():
    mavutil = live._import_mavutil()
    port = free_udp_port()
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{port}",
                                        heartbeat_period=0.0)
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        simulator, context = started(source)
        t = 0.0
        for k in range(32):  # 0.5 s of a ground station streaming at the tick rate
            buttons = 0b100 if k >= 20 else 0  # bit 2 -> formation 2 ("Pentagon")
            sender.mav.manual_control_send(1, 600, -300, 800, 200, buttons)
            time.sleep(0.002)
            t += H
            simulator.AdvanceTo(t)
        command, request, status = ports(source, context)
        np.testing.assert_allclose(command, [-0.3, 0.6, -0.2, 0.6])
        np.testing.assert_array_equal(request, [1, 2])
        assert status[0] == 1 and source.messages_received == 32
        heartbeat = sender.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert heartbeat is not None and heartbeat.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        # Out-of-range messages are rejected and counted; the command is held.
        for _ in range(3):
            sender.mav.manual_control_send(1, 5000, 0, 500, 0, buttons)
        sender.mav.manual_control_send(7, 0, 0, 500, 0, 0)  # addressed to another vehicle
        time.sleep(0.02)
        t += H
        simulator.AdvanceTo(t)
        held, _, status = ports(source, context)
        np.testing.assert_array_equal(held, command)
        assert status[2] == 3
        # The sender stops: stale after stale_timeout, neutral after the ramp.
        t_last = t - H
        simulator.AdvanceTo(t_last + source.stale_timeout + 2 * H)
        assert ports(source, context)[2][0] == 0
        simulator.AdvanceTo(t_last + source.stale_timeout + source.neutral_ramp_time + 2 * H)
        np.testing.assert_array_equal(ports(source, context)[0], 0.0)
        # It resumes when the stream returns.
        sender.mav.manual_control_send(1, -1000, 0, 500, 0, buttons)
        time.sleep(0.01)
        simulator.AdvanceTo(context.get_time() + H)
        np.testing.assert_array_equal(ports(source, context)[0], [0, -1.0, 0, 0])
    finally:
        source.close()
        sender.close()


def test_missing_pygame_gives_the_install_hint(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "pygame", None)  # "import pygame" now raises ImportError
    with pytest.raises(ImportError, match=r"pip install drake-vrb\[joystick\]"):
        PygameJoystickSource(FORMATIONS)
