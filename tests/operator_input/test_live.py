"""The live-source base class: staleness and the neutral ramp, rejected samples, formation
requests, recording, deadzones and axis conventions."""

import logging
import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.operator_input import live
from drake_vrb.operator_input import scripted as op
from drake_vrb.operator_input.live import (
    LiveOperatorSource,
    PollResult,
    apply_deadzone,
    ramp_toward_neutral,
    rising_edges,
)
from drake_vrb.operator_input.live_meshcat import W3C_STANDARD_GAMEPAD
from drake_vrb.operator_input.live_pygame import EXTREME_3D_PRO
from drake_vrb.operator_input.scripted import ScriptedOperator
from drake_vrb.operator_input.stick_filter import JoystickFilter

FORMATIONS = ["Trapezoid", "Line", "Pentagon", "Pyramid"]
H = live.DEFAULT_PERIOD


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


def test_rising_edges():
    assert rising_edges(0b0000, 0b0101) == [0, 2]
    assert rising_edges(0b0101, 0b0111) == [1]
    assert rising_edges(0b0111, 0b0001) == []


def test_axis_mappings_follow_the_operator_convention():
    # Extreme 3D Pro: stick right, stick forward (y negative), twist right, slider toward "+".
    np.testing.assert_allclose(EXTREME_3D_PRO.command([0.5, -0.5, 0.5, -1.0]), [0.5, 0.5, -0.5, 1.0])
    # W3C gamepad: left stick up (y negative) = climb, right stick up = forward.
    np.testing.assert_allclose(W3C_STANDARD_GAMEPAD.command([0.0, -1.0, 1.0, -0.5]), [1.0, 0.5, 0.0, 1.0])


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




def test_stale_input_ramps_to_neutral_once_logged_and_resumes(caplog, live_harness):
    source = FakeDevice(stale_timeout=0.5, neutral_ramp_time=0.5)
    harness = live_harness(source)
    simulator = harness.simulator
    source.value = [1.0, -1.0, 0.5, 0.25]
    simulator.AdvanceTo(1.0)
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, source.value)
    # AdvanceTo(1.0) ends before the update at t = 1.0: the last poll was at 1 - H.
    assert status[0] == 1 and status[1] == H and status[2] == 0
    source.value = None  # unplugged
    caplog.set_level(logging.WARNING, logger="drake_vrb.operator_input")
    simulator.AdvanceTo(1.5)  # within stale_timeout: holds the last valid sample
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, [1.0, -1.0, 0.5, 0.25])
    assert status[0] == 1 and status[1] == pytest.approx(0.5 + H)
    simulator.AdvanceTo(1.5 + 0.25)  # ramping: half way for a full deflection
    command, _, status = harness.ports()
    assert status[0] == 0
    np.testing.assert_allclose(command, [0.5, -0.5, 0.0, 0.0], atol=1e-12)  # 16 ticks of 1/32
    simulator.AdvanceTo(1.0 + 0.5 + 0.5 + H)  # stale_timeout + ramp time (+ one tick)
    command, _, _ = harness.ports()
    np.testing.assert_array_equal(command, 0.0)
    simulator.AdvanceTo(3.0)
    stale_messages = [r for r in caplog.records if "ramp to neutral" in r.getMessage()]
    assert len(stale_messages) == 1
    source.value = [0.0, 0.5, 0.0, 0.0]
    simulator.AdvanceTo(3.0 + H)
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, [0.0, 0.5, 0.0, 0.0])
    assert status[0] == 1
    assert any("resumed" in r.getMessage() for r in caplog.records)


def test_rejected_samples_are_counted_and_never_passed_on(live_harness):
    source = FakeDevice()
    harness = live_harness(source)
    simulator = harness.simulator
    source.value = [0.25, 0, 0, 0]
    simulator.AdvanceTo(0.25)
    source.value, source.valid = [math.nan, 0, 0, 0], False
    simulator.AdvanceTo(0.25 + 4 * H)
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, [0.25, 0, 0, 0])
    assert status[2] == 4
    # A subclass returning an out-of-range command as "valid" is caught by the base class too.
    source.value, source.valid = [0, 2.0, 0, 0], True
    simulator.AdvanceTo(0.25 + 5 * H)
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, [0.25, 0, 0, 0])
    assert status[2] == 5
    assert all(np.all(np.abs(row[1:]) <= 1) and np.all(np.isfinite(row[1:]))
               for row in harness.commands())


def test_button_presses_become_formation_requests(live_harness):
    source = FakeDevice()
    harness = live_harness(source)
    simulator = harness.simulator
    source.value = [0, 0, 0, 0]
    simulator.AdvanceTo(0.5)
    source.presses = [2]
    simulator.AdvanceTo(0.5 + H)
    _, request, _ = harness.ports()
    np.testing.assert_array_equal(request, [1, 2])
    source.presses = [1, 3]  # two presses in one tick: one request, the newest wins
    simulator.AdvanceTo(0.5 + 2 * H)
    _, request, _ = harness.ports()
    np.testing.assert_array_equal(request, [2, 3])
    assert [name for _, name in harness.requests()] == ["Pentagon", "Pyramid"]


def test_recording_replays_exactly_through_the_joystick_filter(tmp_path):
    """A live session (noisy sticks, a dropout with its neutral ramp, button presses) written
    to operator.yaml and replayed by ScriptedOperator feeds the downstream discrete filter the
    same values: the filtered signals are bit-identical."""
    rng = np.random.default_rng(4)
    source = FakeDevice(stale_timeout=0.25, neutral_ramp_time=0.5)

    def run(operator):
        builder = DiagramBuilder()
        builder.AddSystem(operator)
        recording = op.record_session(builder, operator, FORMATIONS) if operator is source else None
        flt = builder.AddSystem(JoystickFilter(period=1 / 128))
        builder.Connect(operator.GetOutputPort("operator_command"), flt.get_input_port(0))
        cmd_log = LogVectorOutput(operator.GetOutputPort("operator_command"), builder, 1 / 128)
        req_log = LogVectorOutput(operator.GetOutputPort("formation_request"), builder, 1 / 128)
        flt_log = LogVectorOutput(flt.GetOutputPort("filtered_command"), builder, 1 / 128)
        diagram = builder.Build()
        simulator = Simulator(diagram)
        simulator.Initialize()
        return simulator, recording, (cmd_log, req_log, flt_log)

    simulator, recording, logs = run(source)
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
    op.write_operator_yaml(recording.script(simulator.get_context()), path)
    script = op.load_operator_yaml(path)
    assert script.interpolation == "hold" and len(script.formation_requests) == 2
    replay_simulator, _, replay_logs = run(ScriptedOperator(script, FORMATIONS))
    replay_simulator.AdvanceTo(t)
    replay = [log.FindLog(replay_simulator.get_context()).data() for log in replay_logs]
    for a, b in zip(live, replay):
        assert a.shape == b.shape
        np.testing.assert_array_equal(a, b)
    assert np.any(live[0] != 0) and live[1][0, -1] == 2  # the test exercised something
