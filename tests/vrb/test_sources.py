"""VRB sources: the teleoperated VRB's jet is consistent (finite differences, integrated snap),
sticks act in the heading frame, yaw stick turns it, V1 slows a VRB heading at an obstacle more
than one passing it; the keyframe source follows the min-snap VRB trajectory."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.vrb.min_snap import min_snap_vrb
from drake_vrb.vrb.obstacle_field import VrbFieldParams, v1_field
from drake_vrb.vrb.sources import VrbDynamicsParams, VrbKeyframeSource, VrbTeleopSource

PERIOD = 1.0 / 128.0


class FunctionSource(LeafSystem):
    """Test helper: output ``name`` = fn(t)."""

    def __init__(self, name, size, fn):
        super().__init__()
        self.DeclareVectorOutputPort(name, size, lambda c, o: o.SetFromVector(fn(c.get_time())),
                                     prerequisites_of_calc={self.time_ticket()})


def filtered(roll=0.0, pitch=0.0, yaw_rate=0.0, throttle=0.0):
    return np.array([roll, 0.0, pitch, 0.0, 0.0, yaw_rate, throttle, 0.0])


def run_teleop(command_fn, duration, through_joystick=False, period=PERIOD, **kwargs):
    """Logged vrb_jet ``(T, 2, 5, 3)`` of a VrbTeleopSource driven by ``command_fn(t)``."""
    builder = DiagramBuilder()
    source = builder.AddSystem(VrbTeleopSource(period=period, **kwargs))
    if through_joystick:
        sticks = builder.AddSystem(FunctionSource("operator_command", 4, command_fn))
        joystick = builder.AddSystem(JoystickFilter(period=period))
        builder.Connect(sticks.get_output_port(), joystick.GetInputPort("operator_command"))
        builder.Connect(joystick.GetOutputPort("filtered_command"), source.GetInputPort("filtered_command"))
    else:
        sticks = builder.AddSystem(FunctionSource("filtered_command", 8, command_fn))
        builder.Connect(sticks.get_output_port(), source.GetInputPort("filtered_command"))
    log = LogVectorOutput(source.GetOutputPort("vrb_jet"), builder, period)
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(duration)
    data = log.FindLog(simulator.get_context())
    return data.sample_times(), data.data().T.reshape(-1, 2, 5, 3)


def test_teleop_jet_is_consistent():
    """Jerky sticks through the joystick filter: each order is the derivative of the previous."""
    def sticks(t):
        return np.array([0.7 * np.sin(1.1 * t), np.sign(np.sin(0.8 * t)),  # square-wave pitch
                         0.8 * np.sin(0.5 * t + 1.0), 0.6 * np.cos(0.9 * t)])
    t, jet = run_teleop(sticks, 12.0, through_joystick=True)
    dt = t[1] - t[0]
    for body in range(2):
        for k in range(4):
            lower, upper = jet[:, body, k], jet[:, body, k + 1]
            scale = np.abs(upper).max()
            if body == 1:
                assert np.all(jet[:, 1, :, :2] == 0.0)  # roll = pitch = 0
            assert scale > 1e-3, (body, k)
            fd = (lower[2:] - lower[:-2]) / (2 * dt)
            assert np.abs(fd - upper[1:-1]).max() < 0.01 * scale, (body, k)
            # integrating order k+1 reproduces order k ("integrating the snap gives the jerk")
            integral = lower[0] + np.concatenate(
                [np.zeros((1, 3)), np.cumsum(0.5 * dt * (upper[1:] + upper[:-1]), axis=0)])
            assert np.abs(integral - lower).max() < 1e-3 * max(np.abs(lower).max(), 1.0), (body, k)


def test_pitch_forward_moves_along_heading_and_roll_moves_right():
    yaw = 0.7
    heading = np.array([np.cos(yaw), np.sin(yaw)])
    right = np.array([np.sin(yaw), -np.cos(yaw)])
    params = VrbDynamicsParams()
    for stick, direction in ((filtered(pitch=1.0), heading), (filtered(roll=0.5), right),
                             (filtered(pitch=-1.0), -heading)):
        t, jet = run_teleop(lambda t: stick, 8.0, initial_position=(1.0, 2.0, 1.5), initial_yaw=yaw,
                            params=params)
        displacement = jet[-1, 0, 0, :2] - np.array([1.0, 2.0])
        speed = np.hypot(*jet[-1, 0, 1, :2])
        np.testing.assert_allclose(displacement / np.linalg.norm(displacement), direction, atol=1e-9)
        assert speed == pytest.approx(params.max_speed * max(abs(stick[0]), abs(stick[2])), rel=1e-3)
        assert np.all(jet[:, 0, 0, 2] == 1.5)  # throttle 0 holds altitude
        np.testing.assert_allclose(jet[:, 1, 0, 2], yaw, atol=0)


def test_yaw_stick_turns_and_throttle_climbs():
    params = VrbDynamicsParams()
    t, jet = run_teleop(lambda t: filtered(yaw_rate=0.5, throttle=1.0), 8.0, params=params)
    final_rate = params.e3 / params.a * 0.5
    assert jet[-1, 1, 1, 2] == pytest.approx(final_rate, rel=1e-3)  # counter-clockwise
    assert np.all(np.diff(jet[:, 1, 0, 2]) >= 0) and jet[-1, 1, 0, 2] > 0.5 * final_rate * 8.0
    assert jet[-1, 0, 1, 2] == pytest.approx(params.e2 / params.a, rel=1e-3)
    # turning while flying forward: the track curves left (heading frame follows the yaw)
    t, jet = run_teleop(lambda t: filtered(pitch=1.0, yaw_rate=1.0), 6.0, params=params)
    velocity = jet[-1, 0, 1, :2]
    # a command rotating at w lags by the chain's phase atan(w/a) + 3 atan(w/alpha)
    w = params.e3 / params.a
    lag = np.arctan(w / params.a) + 3 * np.arctan(w / params.alpha)
    assert np.arctan2(velocity[1], velocity[0]) == pytest.approx(jet[-1, 1, 0, 2] - lag, abs=0.02)
    assert jet[-1, 0, 0, 1] > 1.0


def test_v1_slows_heading_at_obstacle_more_than_passing_sideways():
    """Full forward stick; obstacle straight ahead vs 1.2 m to the side of the track."""
    params = VrbDynamicsParams()
    reductions = {}
    for name, lateral in (("head_on", 0.0), ("sideways", 1.2)):
        obstacles = np.array([[6.0, lateral, 0.5]])
        t, jet = run_teleop(lambda t: filtered(pitch=1.0), 14.0, params=params, obstacles=obstacles)
        _, free = run_teleop(lambda t: filtered(pitch=1.0), 14.0, params=params)
        reductions[name] = (free[:, 0, 1, 0] - jet[:, 0, 1, 0]).max()
        assert jet[-1, 0, 0, 0] > 8.0  # the operator still gets past (B < top speed)
    assert reductions["head_on"] > 0.5 * params.obstacle_field.gain
    assert reductions["head_on"] > 3.0 * reductions["sideways"], reductions
    # the pure field: same surface distance, larger straight ahead than abeam
    obstacle = np.array([[0.0, 0.0, 0.5]])
    ahead = v1_field([-1.5, 0.0], [1.0, 0.0], obstacle, VrbFieldParams())
    abeam = v1_field([0.0, -1.5], [1.0, 0.0], obstacle, VrbFieldParams())
    assert np.linalg.norm(ahead) > 3 * np.linalg.norm(abeam) and ahead[0] < 0 and abeam[1] < 0
    # still VRB: v_hat falls back to the heading
    np.testing.assert_allclose(v1_field([-1.5, 0.0], [0.0, 0.0], obstacle, VrbFieldParams()), ahead)


def test_two_close_posts_cannot_stop_the_operator():
    """V1 summed over obstacles stays below the top stick speed: full stick between posts whose
    pushes add up (three at the default B = 0.6 m/s sum to more than the 1 m/s top speed) still
    flies through."""
    params = VrbDynamicsParams()
    posts = np.array([[6.0, 0.55, 0.5], [6.0, -0.55, 0.5], [6.4, 0.0, 0.3]])
    for p_xy in ([5.5, 0.0], [5.2, 0.05], [6.0, 0.0]):
        field = v1_field(p_xy, [1.0, 0.0], posts, params.obstacle_field)
        assert np.linalg.norm(field) <= params.obstacle_field.gain + 1e-12
    t, jet = run_teleop(lambda t: filtered(pitch=1.0), 20.0, params=params, obstacles=posts)
    velocity = jet[:, 0, 1, 0]
    assert velocity[t > 3.0].min() > 0.3  # B below the top speed, for the sum too
    assert jet[-1, 0, 0, 0] > 8.0  # through and past the posts


def test_field_gain_must_stay_below_top_speed():
    with pytest.raises(ValueError, match="obstacle_field.gain"):
        VrbTeleopSource(params=VrbDynamicsParams(obstacle_field=VrbFieldParams(gain=1.5)))


def test_keyframe_source_follows_min_snap_and_rotates_in_place():
    times = [0.0, 2.0, 5.0]
    positions = [[0, 0, 1.5], [2, 1, 1.5], [2, 0.5, 2.0]]
    euler = [[0, 0, 0], [0.1, 0, 0.8], [0.3, -0.2, 1.57]]
    source = VrbKeyframeSource(times, positions, euler)
    reference = min_snap_vrb(times, positions, euler)
    context = source.CreateDefaultContext()
    for t in (0.0, 1.3, 3.1, 4.2, 4.999, 6.0):
        context.SetTime(t)
        out = source.get_output_port().Eval(context).reshape(2, 5, 3)
        np.testing.assert_allclose(out, reference.jet(t), atol=1e-12)
    # rotate in place: one position, keyframed roll/pitch/yaw
    spin = VrbKeyframeSource([0.0, 3.0, 6.0], [[1, 2, 1.5]] * 3,
                             [[0, 0, 0], [0.3, -0.2, 1.57], [0, 0, 3.14]])
    context = spin.CreateDefaultContext()
    context.SetTime(2.2)
    out = spin.get_output_port().Eval(context).reshape(2, 5, 3)
    assert np.abs(out[1, 1]).max() > 0.1  # rotating ...
    np.testing.assert_allclose(out[0], [[1, 2, 1.5]] + [[0, 0, 0]] * 4, atol=1e-9)  # ... in place
