"""Every scenario number has a documented range that is enforced, and a flight the quadrotors
cannot follow is refused before it is flown."""

import copy
import dataclasses
import math
import pathlib
import re
import types
import typing

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from drake_vrb import feasibility
from drake_vrb.feasibility import stick_step_peaks
from drake_vrb.operator_input.stick_filter import JoystickFilter
from drake_vrb.quadrotor.limits import flight_envelope
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.ranges import RANGES, check_ranges, values_at
from drake_vrb.safety.braking import brake_accel_range
from drake_vrb.safety.filter import BRAKE_PEAK
from drake_vrb.scenario import Scenario, ScenarioError, load_scenario
from drake_vrb.vrb.sources import VrbDynamicsParams, VrbTeleopSource

REPO = pathlib.Path(__file__).resolve().parent.parent
FIVE = REPO / "formations" / "five_quads.yaml"
OVERRIDES = ("mass", "arm_length", "force_constant", "moment_constant", "max_rotor_thrust", "gravity")
# A scenario with every list filled, so that each range has a value to check.
FULL = f"""
num_quads: 5
formations: {FIVE}
duration: 2.0
formation_scale: 1.0
safety: {{tube: false}}   # the formations as they are, in outdoor_gps's wind and GNSS errors
quadrotor: {{overrides: {{{', '.join(f'{name}: {getattr(QuadrotorParams(), name)}' for name in OVERRIDES)}}},
             inertia_diagonal: [0.0015, 0.0025, 0.0035]}}
obstacles: [{{center: [20.0, 0.0], radius: 0.5}},
            {{shape: box, position: [20.0, 4.0, 1.0], size: [1.0, 1.0, 1.0], rpy: [0.0, 0.0, 0.3]}},
            {{shape: capsule, position: [20.0, -4.0, 1.0], radius: 0.2, length: 1.0, axis: [0.0, 1.0, 1.0]}},
            {{shape: half_space, position: [30.0, 0.0, 0.0], normal: [-1.0, 0.0, 0.0]}},
            {{shape: convex, position: [20.0, 8.0, 1.0], points: [[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]}},
            {{shape: sphere, radius: 0.3, motion: {{max_speed: 1.0, max_acceleration: 1.0, keyframes: [
                {{time: 0.0, position: [15.0, 0.0, 1.0], rpy: [0, 0, 0]}},
                {{time: 5.0, position: [15.0, 5.0, 1.0]}}]}}}},
            {{shape: sphere, radius: 0.3, motion: {{max_speed: 1.0, max_acceleration: 1.0, live: {{
                endpoint: "udpin:127.0.0.1:14650", system_id: 7, origin: [47.0, 8.0, 400.0]}}}}}}]
flight_volume:
  ceiling: 6.0
  inclusion: {{polygon: [[-25.0, -25.0], [25.0, -25.0], [25.0, 25.0], [-25.0, 25.0]]}}
  exclusions: [{{polygon: [[10.0, 10.0], [12.0, 10.0], [11.0, 12.0]]}}, {{center: [-10.0, -10.0], radius: 1.0}}]
faults: [{{quad: 1, time: 1.0, kind: drifting, rotors: [0], drift_direction: [1.0, 0.0, 0.0]}}]
operator:
  joystick: [[0.0, 0.0, 0.0, 0.0, 0.0]]
  formation_requests: [{{time: 1.0, formation: Line}}]
  formation_buttons: [0, 1, 2, 3]
visualization: {{highlight: [1]}}
environment:
  preset: outdoor_gps
  seed: 3
  wind: {{mean: [3.0, 0.0, 0.0], turbulence: [0.5, 0.5, 0.3], altitude: 2.0, length_scales: [10.0, 10.0, 2.0],
         modes: 16, period: 0.03125}}
  aerodynamics: {{parasitic_drag: [0.005, 0.005, 0.01], rotor_drag: 1.0e-4, inflow: 2.0e-4,
                 translational_lift: 0.003, flapping: 1.0e-6}}
  motors: {{thrust_coefficient: 5.57e-6, time_constant: 0.005, min_speed: 1.0, max_speed: 1500.0, noise: 1.0}}
  model_error: {{mass_bias: 0.01, mass_spread: 0.03, inertia_bias: 0.01, inertia_spread: 0.1, thrust_bias: 0.01,
                thrust_spread: 0.05, torque_bias: 0.01, torque_spread: 0.05}}
  sensing:
    position: {{period: 0.125, latency: 0.125, noise: [0.02, 0.02, 0.02], drift: [0.03, 0.03, 0.05],
               common_drift: [0.1, 0.1, 0.15], drift_time: 60.0, predicted: true}}
    onboard: {{latency: 0.0078125, velocity_noise: [0.05, 0.05, 0.05], attitude_noise: [0.004, 0.004, 0.004],
              rate_noise: [0.004, 0.004, 0.004]}}
  downwash: {{enabled: true, rotor_radius: 0.075, depth: 3.0, jet_constant: 5.8, spreading_rate: 0.094,
             air_density: 1.225}}
  disturbance: {{peak: [4.0, 2.5], mean: [3.0, 1.5]}}
"""
KEYFRAMES = "keyframes: [{time: 0.0, position: [0, 0, 1.5]}, {time: 5.0, position: [1, 0, 1.5], euler: [0, 0, 0.5]}]"


def write(tmp_path, text, name="scenario.yaml"):
    path = tmp_path / name
    path.write_text(f"num_quads: 5\nformations: {FIVE}\nduration: 2.0\n" + text)
    return path


def range_paths(schema, prefix=""):
    """The RANGES-style path of every number in the scenario schema."""
    hints = typing.get_type_hints(schema)
    for field in dataclasses.fields(schema):
        kind, path = hints[field.name], f"{prefix}{field.name}"
        if typing.get_origin(kind) is types.UnionType:  # X | None
            kind = next(a for a in typing.get_args(kind) if a is not type(None))
        args = typing.get_args(kind)
        if dataclasses.is_dataclass(kind):
            yield from range_paths(kind, path + ".")
        elif kind in (int, float):
            yield path
        elif typing.get_origin(kind) is dict:
            yield from (f"{path}.{name}" for name in OVERRIDES)
        elif typing.get_origin(kind) is list and args[0] in (int, float):
            yield path + "[]"
        elif typing.get_origin(kind) is list and typing.get_origin(args[0]) is list:
            yield path + "[].0"  # joystick rows: their time (the values are checked in [-1, 1])
        elif typing.get_origin(kind) is list and dataclasses.is_dataclass(args[0]):
            yield from range_paths(args[0], path + "[].")


def test_every_number_of_the_schema_has_a_range():
    assert set(range_paths(Scenario)) == set(RANGES)


def test_every_range_is_documented():
    page = (REPO / "docs" / "scenarios.md").read_text()
    missing = [key for key, allowed in RANGES.items() if f"| `{key}` | {allowed} |" not in page]
    assert not missing


def set_first(config, key, value):
    """Set the value at ``key`` (``obstacles[2].size[0]``)."""
    *parents, last = key.replace("[", ".").replace("]", "").split(".")
    node = config
    for part in parents:
        node = node[int(part)] if part.isdigit() else node[part] if isinstance(node, dict) else getattr(node, part)
    if last.isdigit():
        node[int(last)] = value
    elif isinstance(node, dict):
        node[last] = value
    else:
        setattr(node, last, value)


@pytest.mark.parametrize("path", sorted(RANGES))
def test_every_range_is_enforced_at_both_ends(tmp_path, path):
    text = FULL.split("duration: 2.0\n", 1)[1]
    if path.startswith("operator.keyframes"):  # a choreographed VRB has no joystick samples
        text = text.replace("joystick: [[0.0, 0.0, 0.0, 0.0, 0.0]]", KEYFRAMES)
    if path.startswith("flight_volume.inclusion.") and "polygon" not in path:   # a circle instead
        text = text.replace("{polygon: [[-25.0, -25.0], [25.0, -25.0], [25.0, 25.0], [-25.0, 25.0]]}",
                            "{center: [0.0, 0.0], radius: 30.0}")
    config = load_scenario(write(tmp_path, text)).config
    allowed = RANGES[path]
    check_ranges(config)
    key = next(values_at(config, path))[0]
    for value in (allowed.low if allowed.open_low else allowed.low - max(1.0, abs(allowed.low)),
                  allowed.high + max(1.0, abs(allowed.high))):
        broken = copy.deepcopy(config)
        set_first(broken, key, value)
        with pytest.raises(ValueError, match=re.escape(f"{key}: expected a value in {allowed}, got")):
            check_ranges(broken)


def test_the_stick_model_matches_the_flown_vrb():
    """The peak acceleration the feasibility check computes for a full stick step equals the one
    JoystickFilter + VrbTeleopSource produce (to the discretization)."""
    params = VrbDynamicsParams(e1=6.0, a=2.0, alpha=4.0)
    tau, period = 0.1, 1.0 / 512.0
    builder = DiagramBuilder()
    stick = builder.AddSystem(ConstantVectorSource([0.0, 1.0, 0.0, 0.0]))  # full pitch forward
    joystick = builder.AddSystem(JoystickFilter(period, tau))
    vrb = builder.AddSystem(VrbTeleopSource(period, params))
    builder.Connect(stick.get_output_port(), joystick.get_operator_command_input_port())
    builder.Connect(joystick.get_filtered_command_output_port(), vrb.get_filtered_command_input_port())
    log = LogVectorOutput(vrb.get_vrb_jet_output_port(), builder, period)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    simulator.AdvanceTo(6.0)
    jets = log.FindLog(simulator.get_context()).data().T.reshape(-1, 2, 5, 3)
    flown = np.abs(jets[:, 0, 2, 0]).max()  # x acceleration
    predicted = params.e1 / params.a * stick_step_peaks(tau, params.a, params.alpha)[0]
    assert flown == pytest.approx(predicted, rel=0.01)


def test_a_vrb_too_fast_or_too_agile_for_the_quads_is_refused(tmp_path):
    with pytest.raises(ScenarioError, match=r"vrb_dynamics\.e1: the top speed .* = 283\.4 m/s exceeds 100 m/s"):
        load_scenario(write(tmp_path, "vrb_dynamics: {e1: 600.0, a: 3.0}\n"))
    with pytest.raises(ScenarioError, match=r"vrb_dynamics: a full stick .* asks for accelerations up to .* "
                                            r"at most 22\.5 m/s\^2 horizontally"):
        load_scenario(write(tmp_path, "vrb_dynamics: {e1: 90.0, a: 3.0, alpha: 30.0}\n"))
    with pytest.raises(ScenarioError, match=r"vrb_dynamics\.obstacle_field\.gain: 2\.0 m/s must be below"):
        load_scenario(write(tmp_path, "vrb_dynamics: {obstacle_field: {gain: 2.0}}\n"))
    load_scenario(write(tmp_path, "vrb_dynamics: {e1: 9.0, a: 3.0}\n"))  # 3 m/s: fine


def suggested_gains(message, vrb):
    """The suggestions of a full-stick refusal as VrbDynamicsParams: each gain alone, then all
    three scaled (with the V1 gain lowered to half the bound it names, where it names one)."""
    alone = [{key: float(value)} for key, value in re.findall(r"\b(e[123]) <= ([0-9.e+-]+)", message)]
    scaled_part = message.split("scaled by")[1]
    scaled = {key: float(value) for key, value in re.findall(r"\b(e[123]): ([0-9.e+-]+)", scaled_part)}
    bound = re.search(r"obstacle_field\.gain below e1/a = ([0-9.e+-]+)", message)
    field = vrb.obstacle_field if bound is None else dataclasses.replace(vrb.obstacle_field,
                                                                          gain=0.5 * float(bound.group(1)))
    return [dataclasses.replace(vrb, **gains) for gains in alone] + [
        dataclasses.replace(vrb, obstacle_field=field, **scaled)], alone


@pytest.mark.parametrize("gains, radius", [({"e1": 90.0, "alpha": 30.0}, None), ({"e3": 60.0}, None),
                                           ({"e1": 3.0, "e2": 1.5, "e3": 1.5}, 78.0)],
                         ids=["fast", "spinning", "78 m formation"])
def test_a_refused_full_stick_suggests_gains_that_pass(tmp_path, gains, radius):
    """The refusal names the largest e1, e2, e3 that fit (each alone, and all scaled by one
    factor): every suggestion passes the check, and one step of its last digit more does not
    (so it is the largest to 3 digits). The last case is a formation whose outermost slot is
    78 m out (a 5000-quad show's letters), checked directly."""
    vrb = VrbDynamicsParams(**{"a": 3.0, **gains})
    config = dataclasses.replace(Scenario(num_quads=5, formations=str(FIVE)), vrb_dynamics=vrb)
    envelope = flight_envelope(QuadrotorParams())

    def check(vrb):
        if radius is None:  # through load_scenario: every check of the scenario passes
            lines = [f"  {key}: {getattr(vrb, key)!r}\n" for key in ("e1", "e2", "e3", "a", "alpha")]
            lines.append(f"  obstacle_field: {{gain: {vrb.obstacle_field.gain!r}}}\n")
            load_scenario(write(tmp_path, "vrb_dynamics:\n" + "".join(lines)))
        else:
            feasibility.check_teleop_dynamics(dataclasses.replace(config, vrb_dynamics=vrb), envelope, radius)

    with pytest.raises(ValueError, match=r"vrb_dynamics: a full stick .* it fits with .*scaled by") as refused:
        check(vrb)
    suggestions, alone = suggested_gains(str(refused.value), vrb)
    assert alone and len(suggestions) == len(alone) + 1
    for suggestion in suggestions:
        check(suggestion)
    for ((key, value),) in (gains.items() for gains in alone):
        step = 10.0 ** (math.floor(math.log10(value)) - 2)
        with pytest.raises(ValueError, match="full stick"):
            check(dataclasses.replace(vrb, **{key: value + step}))


def test_keyframes_asking_for_impossible_accelerations_are_refused(tmp_path):
    frames = ("operator:\n  keyframes:\n    - {time: 0.0, position: [0, 0, 1.5]}\n"
              "    - {time: %s, position: [100, 0, 1.5]}\n")
    with pytest.raises(ScenarioError, match=r"operator\.keyframes\[0\]: the motion to keyframes\[1\] \(0\.01 s "
                                            r"later.*asks for accelerations up to .*e\+06 m/s\^2"):
        load_scenario(write(tmp_path, frames % "0.01"))
    load_scenario(write(tmp_path, frames % "20.0"))  # 100 m in 20 s: a peak of ~1.9 m/s^2
    # A pitch flip in 0.1 s swings the outermost slots far beyond the envelope.
    with pytest.raises(ScenarioError, match=r"operator\.keyframes\[0\]"):
        load_scenario(write(tmp_path, "operator:\n  keyframes:\n    - {time: 0.0, position: [0, 0, 1.5]}\n"
                                      "    - {time: 0.1, position: [0, 0, 1.5], euler: [0, 3.14, 0]}\n"))


def test_a_too_short_transformation_is_refused_with_the_shortest_that_fits(tmp_path):
    with pytest.raises(ScenarioError, match=r"transformation_duration: 0\.1 s for \w+ -> \w+ .* use at least "
                                            r"([0-9.]+) s") as raised:
        load_scenario(write(tmp_path, "transformation_duration: 0.1\n"))
    shortest = float(re.search(r"use at least ([0-9.]+) s", str(raised.value)).group(1))
    load_scenario(write(tmp_path, f"transformation_duration: {shortest * 1.01}\n"))
    with pytest.raises(ScenarioError, match="transformation_duration"):
        load_scenario(write(tmp_path, f"transformation_duration: {shortest * 0.95}\n"))
    # The check's bound is a lower bound: every planned transformation's peak acceleration is
    # at least the smoothstep's over the directed Hausdorff distance (brute force here).
    library, duration = load_scenario(write(tmp_path, "")).library, 2.0
    for (a, b), plan in library.transformations(duration).items():
        start, target = library[a].positions, library[b].positions
        hausdorff = np.linalg.norm(target[:, None] - start[None], axis=-1).min(axis=1).max()
        times = np.linspace(0.0, duration, 2001)
        planned = max(np.linalg.norm(plan.jet(t)[:, 2], axis=-1).max() for t in times)
        assert planned >= feasibility.SMOOTHSTEP_PEAK_ACCELERATION * hausdorff / duration ** 2 * 0.999, (a, b)


def test_a_control_period_the_loop_is_unstable_at_is_refused(tmp_path):
    rates = "rates: {controller: 0.0625, planning: 0.0625}\nlog: {period: 0.0625}\nvisualization: {period: 0.0625}\n"
    with pytest.raises(ScenarioError, match=r"rates\.controller: the sampled hover loop .* unstable at 0\.0625 s; "
                                            r"the longest stable control period is about 0\.04\d+ s"):
        load_scenario(write(tmp_path, rates))
    load_scenario(write(tmp_path, rates.replace("0.0625", "0.03125")))


def test_slots_closer_than_two_quad_radii_are_refused(tmp_path):
    library = tmp_path / "tight.yaml"
    library.write_text("num_quads: 3\nsafety_diameter: 0.3\nformations:\n  - {name: A, generator: {kind: line}}\n")
    text = f"num_quads: 3\nformations: {library}\nduration: 2.0\n"
    with pytest.raises(ScenarioError, match=r"formations: the safety diameter 0\.3 m .* less than two quad radii "
                                            r"\(0\.45 m"):
        load_scenario(write_text(tmp_path, text))
    load_scenario(write_text(tmp_path, text + "quadrotor: {preset: crazyflie}\n"))  # 2 x 0.069 m


def write_text(tmp_path, text):
    path = tmp_path / "scenario.yaml"
    path.write_text(text)
    return path


def test_a_transformation_faster_than_the_brake_is_noted_with_the_remedies(tmp_path):
    box = "safety: {max_tilt: 15.0}\n"                                # a gentle acceleration box
    slow = load_scenario(write(tmp_path, box + "transformation_duration: 10.0\n"))
    assert slow.notes == ()
    fast = load_scenario(write(tmp_path, box + "transformation_duration: 2.5\n"))
    (note,) = fast.notes
    limit = fast.config.safety.certifiable_speed(fast.params)       # 1.47 m/s
    peak, duration = (float(x) for x in re.search(r"at ([\d.]+) m/s or more .* >= ([\d.]+) s", note).groups())
    assert peak > limit and "safety.brake_rate <=" in note
    # the suggested duration is what brings the smoothstep's peak speed down to the limit
    assert load_scenario(write(tmp_path, box + f"transformation_duration: {duration * 1.01:.4f}\n")).notes == ()
    # the brake's peak deceleration from cruise (exact extremes): BRAKE_PEAK brake_rate v
    _, lowest = brake_accel_range(np.array([[2.0, 0.0, 0.0, 0.0]]), 8.0)
    assert lowest[0] == pytest.approx(-BRAKE_PEAK * 8.0 * 2.0, rel=1e-9)


def test_the_formations_grow_to_the_tracking_tube_and_a_smaller_set_scale_is_refused(tmp_path):
    """indoor_mocap: the library is scaled so that its safety diameter is the tube's
    separation (noted) and the layer keeps that separation and the tube's margin; outdoors the
    boundary cutoff is raised past the tube's margin (noted); a set formation_scale below what
    the tube needs is an error naming the key; safety.tube false keeps the library as it is;
    the ideal world changes nothing."""
    ideal = load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 2.0]}\n"))
    assert ideal.formation_scale == 1.0 and ideal.safety_constants().separation == 0.6
    indoor = load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 2.0]}\n"
                                           "environment: {preset: indoor_mocap}\n"))
    tube = indoor.tube
    assert indoor.formation_scale == pytest.approx(tube.separation / 0.6)
    assert indoor.library.safety_diameter == pytest.approx(tube.separation)
    assert indoor.safety_constants().separation == pytest.approx(tube.separation)
    assert indoor.safety_constants().margin == pytest.approx(tube.margin)
    assert any("formations: scaled by" in note for note in indoor.notes)
    outdoor = load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 4.0]}\n"
                                            "environment: {preset: outdoor_gps}\n"))
    assert outdoor.config.fields.boundary_cutoff > outdoor.tube.margin > 0.8
    assert any("fields.boundary_cutoff: raised from 0.8" in note for note in outdoor.notes)
    with pytest.raises(ScenarioError, match=r"formation_scale: 1\.5 keeps the quads 0\.9 m apart"):
        load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 2.0]}\nformation_scale: 1.5\n"
                                      "environment: {preset: indoor_mocap}\n"))
    as_is = load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 2.0]}\nsafety: {tube: false}\n"
                                          "environment: {preset: indoor_mocap}\n"))
    assert as_is.formation_scale == 1.0 and as_is.safety_constants().separation == 0.6


def test_a_start_inside_the_tubes_margin_from_the_ground_names_the_tube(tmp_path):
    with pytest.raises(ScenarioError, match="ground_height.*the tracking tube of this environment"):
        load_scenario(write(tmp_path, "initial_vrb: {position: [0.0, 0.0, 1.5]}\nenvironment: {preset: outdoor_gps}\n"))
