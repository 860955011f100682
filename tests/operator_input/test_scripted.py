"""Scripted operator input: validation names the key, hold and request timing, the YAML round
trip."""

import math

import numpy as np
import pytest

from drake_vrb.operator_input import live
from drake_vrb.operator_input.scripted import (
    FormationRequest,
    OperatorScript,
    OperatorScriptError,
    ScriptedOperator,
    VrbKeyframe,
    formation_request_at,
    sample_joystick,
    validate_operator_script,
)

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
