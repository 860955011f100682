"""JoystickFilter: analytic first-order step response, exact derivatives vs finite differences,
yaw = integral of the filtered yaw rate, and counted rejection of bad samples; plus the
ScriptedOperator that feeds it (its per-step lookup equals operator.sample_joystick exactly)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.operator_input.stick_filter import JoystickFilter, check_command, filter_step

TAU = 0.1


class CommandSource(LeafSystem):
    """Test helper: ``operator_command`` = fn(t)."""

    def __init__(self, fn):
        super().__init__()
        self.DeclareVectorOutputPort("operator_command", 4,
                                     lambda c, o: o.SetFromVector(fn(c.get_time())),
                                     prerequisites_of_calc={self.time_ticket()})


def run(fn, duration, period, **kwargs):
    builder = DiagramBuilder()
    source = builder.AddSystem(CommandSource(fn))
    joystick = builder.AddSystem(JoystickFilter(period=period, time_constant=TAU, **kwargs))
    builder.Connect(source.get_output_port(), joystick.GetInputPort("operator_command"))
    log = LogVectorOutput(joystick.GetOutputPort("filtered_command"), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(duration)
    context = simulator.get_context()
    data = log.FindLog(context)
    return (data.sample_times(), data.data().T, joystick,
            joystick.GetMyContextFromRoot(context))


def test_step_response_matches_analytic_first_order():
    u = np.array([0.5, -0.3, 0.8, 1.0])
    period = 1.0 / 128.0
    t, out, _, _ = run(lambda t: u, 1.0, period)
    # The update at t_{k-1} stores the filter at t_k; everything sampled at t_k (the logger,
    # other discrete systems) sees that value before the update at t_k: exact at t_k.
    s = t
    decay = np.exp(-s / TAU)
    for column, value in zip((0, 2, 5, 6), u):
        np.testing.assert_allclose(out[:, column], value * (1 - decay), rtol=0, atol=1e-12)
    # derivatives are left limits: 0 at t = 0 (sticks centred before the run), then exact
    for column, value in zip((1, 3, 7), (u[0], u[1], u[3])):
        assert out[0, column] == 0.0
        np.testing.assert_allclose(out[1:, column], value / TAU * decay[1:], rtol=0, atol=1e-10)
    # yaw = integral of the filtered yaw rate u (1 - e^{-t/tau})
    np.testing.assert_allclose(out[:, 4], u[2] * (s - TAU * (1 - decay)), rtol=0, atol=1e-12)


def test_derivatives_match_finite_differences_of_the_filtered_signal():
    period = 1.0 / 1024.0

    def fn(t):
        return np.array([0.8 * np.sin(2.0 * t), 0.6 * np.cos(3.0 * t), 0.5 * np.sin(1.3 * t),
                         0.9 * np.sin(0.7 * t + 0.2)])
    t, out, _, _ = run(fn, 4.0, period)
    for value, rate in ((0, 1), (2, 3), (6, 7)):
        fd = (out[2:, value] - out[:-2, value]) / (2 * period)
        scale = np.abs(out[:, rate]).max()
        assert scale > 0.5
        # left-limit derivative of a ZOH-driven filter: error O(period / tau) of the scale
        np.testing.assert_allclose(out[1:-1, rate], fd, rtol=0, atol=0.01 * scale)


def test_yaw_is_the_integral_of_the_yaw_rate():
    period = 1.0 / 256.0
    t, out, _, _ = run(lambda t: np.array([0, 0, np.sin(1.5 * t) * 0.9, 0]), 5.0, period)
    yaw_rate, yaw = out[:, 5], out[:, 4]
    trapezoid = np.concatenate([[0.0], np.cumsum(0.5 * period * (yaw_rate[1:] + yaw_rate[:-1]))])
    # (a left-rectangle "yaw += rate * h" integrator would be off by ~2e-3 here)
    np.testing.assert_allclose(yaw - yaw[0], trapezoid, rtol=0, atol=5e-5)
    assert np.abs(yaw).max() > 0.5


def test_bad_samples_are_rejected_counted_and_held():
    period = 1.0 / 128.0
    good = np.array([0.4, 0.2, -0.5, 0.1])

    def fn(t):
        if 0.25 <= t < 0.255:
            return np.array([np.nan, 0.2, -0.5, 0.1])
        if 0.5 <= t < 0.505:
            return np.array([0.4, 1.5, -0.5, 0.1])  # pitch out of range
        return good
    t, out, joystick, context = run(fn, 1.0, period)
    assert joystick.rejection_counts(context) == {"non_finite": 1, "out_of_range": 1}
    # holding the last accepted command: identical to a run that never saw the bad samples
    _, clean, _, _ = run(lambda t: good, 1.0, period)
    np.testing.assert_allclose(out, clean, rtol=0, atol=1e-14)
    assert np.all(np.isfinite(out))
    with pytest.raises(ValueError, match=r"t = 0.25 s: operator_command \['roll'\]: expected finite"):
        run(fn, 1.0, period, on_invalid="raise")
    kind, message = check_command([0.4, 1.5, -0.5, 0.1])
    assert kind == "out_of_range" and "['pitch']" in message and "[-1, 1]" in message


def test_filter_step_is_exact_for_held_input():
    """Many small steps equal one big step for a constant input (exact discretisation)."""
    x = np.array([0.1, 0.0, -0.2, 0.0, 0.3, 0.4, -0.5, 0.0])
    u = np.array([0.7, -0.1, -0.6, 0.2])
    small = x
    for _ in range(64):
        small = filter_step(small, u, TAU, 1.0 / 640.0)
    np.testing.assert_allclose(small, filter_step(x, u, TAU, 0.1), rtol=0, atol=1e-13)


def test_boundary_and_infinite_samples():
    """Exactly +-1 is accepted; +-inf is counted as non-finite, just above 1 as out of range."""
    period = 1.0 / 128.0
    samples = {0.25: [np.inf, 0, 0, 0], 0.5: [0, -np.inf, 0, 0], 0.75: [0, 0, np.nextafter(1.0, 2.0), 0]}

    def fn(t):
        for start, sample in samples.items():
            if start <= t < start + 0.005:
                return np.array(sample, dtype=float)
        return np.array([1.0, -1.0, 1.0, -1.0])
    _, out, joystick, context = run(fn, 1.0, period)
    assert joystick.rejection_counts(context) == {"non_finite": 2, "out_of_range": 1}
    _, clean, _, _ = run(lambda t: np.array([1.0, -1.0, 1.0, -1.0]), 1.0, period)
    np.testing.assert_array_equal(out, clean)


def test_scripted_operator_equals_sample_joystick_bit_for_bit():
    """ScriptedOperator evaluates its script per step without numpy (bisect on lists); its
    outputs must equal sample_joystick / formation_request_at exactly, at the sample times,
    one ulp either side, between samples and beyond both ends."""
    from drake_vrb.operator_input.scripted import (
        FormationRequest,
        OperatorScript,
        ScriptedOperator,
        formation_request_at,
        joystick_samples,
        sample_joystick,
    )
    rng = np.random.default_rng(5)
    times = np.array([0.0, 0.3, 1.0, 1.0 + 1 / 3, 2.5, 4.0])
    rows = rng.uniform(-1.0, 1.0, (len(times), 4))
    rows[3] = rows[2]  # a constant segment
    requests = [FormationRequest(time=0.5, formation="b"), FormationRequest(time=2.0, formation="a")]
    grid = np.concatenate([np.arange(-0.5, 5.0, 1.0 / 64.0), times, np.nextafter(times, 9.0),
                           np.nextafter(times, -9.0), [0.5, 2.0, np.nextafter(0.5, 9.0)]])
    for interpolation in ("hold", "linear"):
        script = OperatorScript(joystick=np.c_[times, rows].tolist(), interpolation=interpolation,
                                formation_requests=requests)
        operator = ScriptedOperator(script, ["a", "b"])
        context = operator.CreateDefaultContext()
        expected = sample_joystick(joystick_samples(script), grid, interpolation)
        for t, command in zip(grid, expected):
            context.SetTime(float(t))
            np.testing.assert_array_equal(operator.GetOutputPort("operator_command").Eval(context), command)
            np.testing.assert_array_equal(operator.GetOutputPort("formation_request").Eval(context),
                                          formation_request_at([0.5, 2.0], [1, 0], float(t)))
    empty = ScriptedOperator(OperatorScript(joystick=[], interpolation="linear"), ["a"])
    np.testing.assert_array_equal(empty.GetOutputPort("operator_command").Eval(empty.CreateDefaultContext()), 0.0)
