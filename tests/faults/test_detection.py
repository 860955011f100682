"""Detection: a quad is found failed after its error has exceeded the threshold for the time, or
its link is lost, and its keep-out then holds its estimated state; the failed quads stop being
part of the swarm for the safety layer, which certifies the others against the keep-outs."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_vrb.faults.config import FaultDetection
from drake_vrb.faults.detection import FaultDetector, keep_out_rows
from drake_vrb.geometry.movers import ACCELERATION, EXTRA_REACH, MOTION_SIZE, PARKED, POSITION, VELOCITY
from drake_vrb.geometry.queries import distance_matrix
from drake_vrb.geometry.world import World
from drake_vrb.math.layouts import FLAT_SIZE, STATE_SIZE
from drake_vrb.safety.filter import STATUS, SafetyFilter

PERIOD = 1.0 / 64.0


def detector_run(fn_state, fn_status=None, seconds=2.0, rows=2, n=4, detection=None, time_function_source=None):
    builder = DiagramBuilder()
    detector = builder.AddSystem(FaultDetector(n, detection or FaultDetection(error=0.3, time=0.1), rows, PERIOD))
    state = builder.AddSystem(time_function_source("state", STATE_SIZE * n, fn_state))
    zeros = np.zeros(FLAT_SIZE * n)
    reference = builder.AddSystem(time_function_source("flat_reference", FLAT_SIZE * n, lambda t: zeros))
    builder.Connect(state.get_output_port(), detector.get_state_input_port())
    builder.Connect(reference.get_output_port(), detector.get_flat_reference_input_port())
    if fn_status is not None:
        status = builder.AddSystem(time_function_source("status", n, fn_status))
        builder.Connect(status.get_output_port(), detector.get_vehicle_status_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(seconds)
    context = detector.GetMyContextFromRoot(simulator.get_context())
    return {name: detector.GetOutputPort(name).Eval(context).copy()
            for name in ("cooperative", "keep_out_motion", "keep_out_status", "detections")}


def test_a_quad_over_the_error_for_the_time_is_found_failed(time_function_source):
    """Quad 1 departs at 0.5 m/s from t = 1 s: past 0.3 m at 1.6 s, found 0.1 s later; quad 3
    crosses the threshold for a moment only and stays healthy."""
    def state(t):
        s = np.zeros((4, STATE_SIZE))
        s[1, 0] = 0.5 * max(t - 1.0, 0.0)
        s[1, 6] = 0.5 if t > 1.0 else 0.0
        s[3, 1] = 0.35 if 0.5 <= t < 0.55 else 0.0
        return s
    out = detector_run(state, time_function_source=time_function_source)
    np.testing.assert_array_equal(out["cooperative"], [1, 0, 1, 1])
    assert 1.7 - 2 * PERIOD <= out["detections"][1] <= 1.7 + 2 * PERIOD
    assert out["detections"][[0, 2, 3]].tolist() == [-1, -1, -1]
    motion = out["keep_out_motion"].reshape(2, MOTION_SIZE)
    np.testing.assert_allclose(motion[0, POSITION], [0.5 * (2.0 - PERIOD - 1.0), 0, 0], atol=1e-9)
    np.testing.assert_allclose(motion[0, VELOCITY], [0.5, 0, 0])
    assert np.all(motion[1, POSITION] == PARKED)             # the second row is free


def test_a_lost_link_fails_the_vehicle_at_once_where_it_was_last_seen(time_function_source):
    def state(t):
        s = np.zeros((4, STATE_SIZE))
        s[2, :3], s[2, 6:9] = [1.0, 2.0, 3.0], [2.0, 0.0, 0.0]
        return s
    loose = FaultDetection(error=10.0, velocity_error=10.0)       # (only the link counts here)
    out = detector_run(state, lambda t: [1, 1, 0 if t > 0.5 else 1, 1], seconds=1.0, detection=loose,
                       time_function_source=time_function_source)
    assert out["cooperative"].tolist() == [1, 1, 0, 1] and 0.5 <= out["detections"][2] <= 0.5 + 2 * PERIOD
    motion, status = out["keep_out_motion"].reshape(2, MOTION_SIZE), out["keep_out_status"].reshape(2, -1)
    np.testing.assert_allclose(motion[0, POSITION], [1.0, 2.0, 3.0])
    assert np.all(motion[0, VELOCITY] == 0) and np.all(motion[0, ACCELERATION] == 0)
    assert status[0, EXTRA_REACH] == 2.0 ** 2 / (2 * 2.0) + 1.0     # its stopping distance and its drift


def test_more_failures_than_rows_keep_the_first_ones(time_function_source):
    out = detector_run(lambda t: np.tile(np.r_[np.full(3, 1.0), np.zeros(9)], (4, 1)) * min(t, 1.0), rows=2,
                       time_function_source=time_function_source)
    assert out["cooperative"].tolist() == [0, 0, 0, 0]
    assert np.all(out["keep_out_motion"].reshape(2, MOTION_SIZE)[:, 0] < PARKED)


def test_the_safety_layer_certifies_the_healthy_against_the_keep_out(time_function_source):
    """Two quads fly head on; one is found failed and stops: the other's reference keeps the
    margin from the failed one's keep-out (a sphere of its body radius grown by what it can
    reach within the horizon at an acceleration error of 2 m/s^2), while the failed one's
    reference, no longer following its nominal (which flies on at 0.5 m/s), brakes to a stop
    where it was: without a jump, within the brake's stopping distance (v times its four poles'
    time constants, 4 / brake_rate)."""
    from drake_vrb.quadrotor.params import QuadrotorParams
    from drake_vrb.safety.filter import SafetyParams, safety_constants

    params = QuadrotorParams()
    world = World.make(np.zeros((0, 3)), keep_outs=keep_out_rows(1, params.radius, 2.0))
    constants = safety_constants(SafetyParams(), params, 0.6, PERIOD)
    n = 2
    builder = DiagramBuilder()
    safety = builder.AddSystem(SafetyFilter(n, constants, world))

    def nominal(t):
        flat = np.zeros((n, 5, 4))
        flat[0, 0, :3], flat[0, 1, 0] = [-4.0 + 1.0 * t, 0.0, 2.0], 1.0
        flat[1, 0, :3], flat[1, 1, 1] = [4.0, 0.5 * t, 2.0], 0.5
        flat[1, 0, 3], flat[1, 1, 3] = 0.2 * t, 0.2          # and turns at 0.2 rad/s
        return flat
    source = builder.AddSystem(time_function_source("nominal", FLAT_SIZE * n, nominal))
    cooperative = builder.AddSystem(time_function_source("cooperative", n, lambda t: [1.0, 0.0 if t > 1.0 else 1.0]))

    def keep_out(t):
        m = np.zeros(MOTION_SIZE)
        m[POSITION] = [4.0, 0.0, 2.0]
        return m
    motion = builder.AddSystem(time_function_source("motion", MOTION_SIZE, keep_out))
    seen = builder.AddSystem(time_function_source("seen", 4, lambda t: [1.0 if t > 1.0 else 0.0, 0, 0, 0]))
    builder.Connect(source.get_output_port(), safety.get_nominal_reference_input_port())
    builder.Connect(cooperative.get_output_port(), safety.get_cooperative_input_port())
    builder.Connect(motion.get_output_port(), safety.get_obstacle_motion_input_port())
    builder.Connect(seen.get_output_port(), safety.get_obstacle_status_input_port())
    simulator = Simulator(builder.Build())
    closest, failed = np.inf, []
    for t in np.arange(0.5, 12.0, 0.25):
        simulator.AdvanceTo(t)
        context = safety.GetMyContextFromRoot(simulator.get_context())
        x = safety.get_flat_reference_output_port().Eval(context).reshape(n, 5, 4)
        table = safety.shapes_at(context)
        closest = min(closest, distance_matrix(table, x[:1, 0, :3])[0, -1] if t > 1.1 else np.inf)
        failed.append(x[1, :2].copy())
    failed = np.array(failed)                                # (T, position and velocity, xyz + yaw)
    assert np.abs(np.diff(failed[:, 0, 1])).max() <= 0.5 * 0.25 + 1e-9            # no faster than it flew
    stop = 4.0 * 0.5 / constants.brake.omega      # from where it was at the first tick past t = 1 s
    assert 0.5 < failed[-1, 0, 1] <= 0.5 * (1.0 + 2 * PERIOD) + stop + 1e-9 and np.abs(failed[-1, 1]).max() < 1e-6
    turn = 4.0 * 0.2 / constants.brake.omega                 # its yaw brakes to a stop the same way
    assert 0.2 < failed[-1, 0, 3] <= 0.2 * (1.0 + 2 * PERIOD) + turn + 1e-9
    np.testing.assert_allclose(failed[:, 0, [0, 2]], [[4.0, 2.0]] * len(failed), atol=1e-12)
    horizon = constants.mover_horizon + PERIOD
    reach = 0.5 * 2.0 * horizon ** 2
    assert closest >= constants.margin + reach - 1e-9 and closest < constants.margin + reach + 0.2
    assert safety.get_safety_status_output_port().Eval(context)[STATUS["violations"]] == 0
