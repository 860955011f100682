"""Injected faults: each kind's own reference, the motors a motor loss stops, and the systems'
timing (a fault takes hold at the first tick at or after its time)."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_vrb.faults.config import Fault, FaultDetection, check_faults
from drake_vrb.faults.injection import ReferenceFaults, RotorFaults, faulty_reference, rotor_mask
from drake_vrb.math.layouts import FLAT_SIZE

CAPTURED = np.zeros((5, 4))
CAPTURED[0] = [1.0, 2.0, 3.0, 0.4]
CAPTURED[1] = [0.5, -0.2, 0.1, 0.3]
CAPTURED[2] = [0.1, 0.1, 0.1, 0.0]


@pytest.mark.parametrize("kind, position, velocity", [
    ("frozen", [1.0, 2.0, 3.0], [0.0, 0.0, 0.0]),
    ("unresponsive", [1.0 + 0.5 * 2, 2.0 - 0.2 * 2, 3.0 + 0.1 * 2], [0.5, -0.2, 0.1]),     # 2 s into its 3 s
    ("drifting", None, None),
])
def test_each_kind_flies_its_own_reference(kind, position, velocity):
    fault = Fault(quad=0, time=10.0, kind=kind, drift_speed=0.4, drift_direction=[0.0, 1.0, 0.0])
    out = faulty_reference(fault, CAPTURED, 12.0)
    if kind == "drifting":
        position, velocity = [1.0, 2.0 + 0.4 * 2, 3.0], [0.0, 0.4, 0.0]
    np.testing.assert_allclose(out[0, :3], position)
    np.testing.assert_allclose(out[1, :3], velocity)
    assert out[0, 3] == CAPTURED[0, 3] and np.all(out[2:] == 0.0)     # its yaw held, no acceleration


def test_an_unresponsive_quad_holds_after_its_duration():
    fault = Fault(quad=0, time=10.0, kind="unresponsive", duration=3.0)
    np.testing.assert_allclose(faulty_reference(fault, CAPTURED, 20.0)[0, :3], CAPTURED[0, :3] + 3.0 * CAPTURED[1, :3])
    assert np.all(faulty_reference(fault, CAPTURED, 20.0)[1] == 0.0)


def test_motor_loss_stops_its_rotors_then_all_four():
    fault = Fault(quad=1, time=2.0, kind="motor_loss", rotors=[0, 2], termination_delay=0.5)
    np.testing.assert_array_equal(rotor_mask([fault], 3, 1.99), np.ones((3, 4)))
    np.testing.assert_array_equal(rotor_mask([fault], 3, 2.0)[1], [0, 1, 0, 1])
    np.testing.assert_array_equal(rotor_mask([fault], 3, 2.5)[1], [0, 0, 0, 0])
    assert rotor_mask([fault], 3, 9.0)[[0, 2]].min() == 1.0


def test_the_systems_take_hold_at_the_first_tick_at_or_after_the_fault():
    n, period = 3, 0.25
    flat = np.arange(FLAT_SIZE * n, dtype=float) * 0.01
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVectorSource(flat))
    faults = [Fault(quad=2, time=0.6, kind="drifting", drift_direction=[1.0, 0.0, 0.0]),
              Fault(quad=0, time=0.6, kind="motor_loss")]
    system = builder.AddSystem(ReferenceFaults(n, faults, period))
    rotors = builder.AddSystem(RotorFaults(n, faults, quad_radius=0.2))
    thrust = builder.AddSystem(ConstantVectorSource(np.ones(4 * n)))
    state = builder.AddSystem(ConstantVectorSource(np.zeros(12 * n)))
    builder.Connect(source.get_output_port(), system.get_flat_reference_input_port())
    builder.Connect(thrust.get_output_port(), rotors.get_rotor_thrusts_input_port())
    builder.Connect(state.get_output_port(), rotors.get_state_input_port())
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    for t, captured in ((0.7, False), (0.76, True), (1.5, True)):
        simulator.AdvanceTo(t)
        out = system.get_flat_reference_output_port().Eval(system.GetMyContextFromRoot(context)).reshape(n, 5, 4)
        np.testing.assert_array_equal(out[:2], flat.reshape(n, 5, 4)[:2])          # the others untouched
        if captured:     # captured at t = 0.75 (the first tick after 0.6): drifting from the 0.6 s fault time
            np.testing.assert_allclose(out[2, 0, 0], flat.reshape(n, 5, 4)[2, 0, 0] + 0.3 * (t - 0.6))
        else:
            np.testing.assert_array_equal(out[2], flat.reshape(n, 5, 4)[2])
    thrusts = rotors.get_rotor_thrusts_output_port().Eval(rotors.GetMyContextFromRoot(context)).reshape(n, 4)
    np.testing.assert_array_equal(thrusts, [[0, 0, 0, 0], [1, 1, 1, 1], [1, 1, 1, 1]])
    held = rotors.get_held_output_port().Eval(rotors.GetMyContextFromRoot(context))
    np.testing.assert_array_equal(held, [1, 0, 0])     # quad 0 lies on the ground (z = 0 <= radius)


@pytest.mark.parametrize("fault, message", [
    (Fault(quad=9, kind="frozen"), r"faults\[0\]\.quad: expected a quad of the swarm \(0\.\.4\)"),
    (Fault(quad=1, kind="melted"), r"faults\[0\]\.kind: expected one of"),
    (Fault(quad=1, kind="motor_loss", rotors=[4]), r"faults\[0\]\.rotors: expected rotor indices"),
    (Fault(quad=1, kind="frozen", time=99.0), r"faults\[0\]\.time: expected a time within the run"),
    (Fault(quad=1, kind="drifting", drift_direction=[0, 0, 0]), r"faults\[0\]\.drift_direction"),
])
def test_bad_faults_are_named(fault, message):
    with pytest.raises(ValueError, match=message):
        check_faults([fault], FaultDetection(), 5, 20.0)
    with pytest.raises(ValueError, match=r"faults\[1\]\.quad: quad 1 already fails"):
        check_faults([Fault(quad=1, kind="frozen"), Fault(quad=1, kind="drifting")], FaultDetection(), 5, 20.0)
