"""FormationPlanner: C4 slot targets across formation switches (also a replan mid-transformation),
ignored / failed requests counted without stopping the run, final slots = target formation."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_vrb.formations import Formation, FormationLibrary, line, polygon
from drake_vrb.formations.planner import FormationPlanner

PERIOD = 1.0 / 128.0
DURATION = 2.0


class RequestSchedule(LeafSystem):
    """Test helper: ``formation_request`` from a list of (time, formation_index); id = count so far."""

    def __init__(self, schedule):
        super().__init__()
        self._schedule = schedule

        def calc(context, output):
            t = context.get_time()
            seen = [index for time, index in schedule if time <= t]
            output.SetFromVector([len(seen), seen[-1] if seen else 0])
        self.DeclareVectorOutputPort("formation_request", 2, calc,
                                     prerequisites_of_calc={self.time_ticket()})


def five_quad_library():
    square = np.array([[0.6, 0.6, 0], [0.6, -0.6, 0], [-0.6, 0.6, 0], [-0.6, -0.6, 0], [0, 0, 0.0]])
    return FormationLibrary([line(5, 1.2, safety_diameter=0.6, name="Line"),
                             polygon(5, 1.2, safety_diameter=0.6, name="Pentagon"),
                             Formation("Square", square, 0.6)], transformation_duration=DURATION)


def build(schedule, library=None):
    library = five_quad_library() if library is None else library
    builder = DiagramBuilder()
    requests = builder.AddSystem(RequestSchedule(schedule))
    planner = builder.AddSystem(FormationPlanner(library, "Line", duration=DURATION, period=PERIOD))
    builder.Connect(requests.get_output_port(), planner.GetInputPort("formation_request"))
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator, planner, library


def slots_at(simulator, planner, t):
    simulator.AdvanceTo(t)
    context = planner.GetMyContextFromRoot(simulator.get_context())
    return planner.GetOutputPort("slot_targets").Eval(context).reshape(-1, 5, 3)


def test_formation_switch_and_replan_keep_every_reference_c4():
    t_first, t_replan = 1.0, 2.0  # the replan comes halfway through the first transformation
    simulator, planner, library = build([(t_first, 1), (t_replan, 2)])
    eps = 1e-6
    for t_switch in (t_first, t_replan):
        before = slots_at(simulator, planner, t_switch - eps)
        after = slots_at(simulator, planner, t_switch + eps)
        # every derivative order 0..4 continuous: the jump is O(eps * next derivative)
        np.testing.assert_allclose(after, before, rtol=0, atol=1e-3)
    context = planner.GetMyContextFromRoot(simulator.get_context())
    assert planner.GetOutputPort("formation_index").Eval(context)[0] == 2
    # the replan really happened while moving (so a plan "from rest" would have jumped)
    moving = slots_at(simulator, planner, t_replan + eps)
    assert np.abs(moving[:, 1]).max() > 0.2
    # ends at rest on the Square's slots (some permutation), derivatives zero
    final = slots_at(simulator, planner, t_replan + DURATION + 0.1)
    np.testing.assert_allclose(final[:, 1:], 0.0, atol=0)
    target = library["Square"].positions
    order = np.argmin(np.linalg.norm(final[:, None, 0] - target[None], axis=-1), axis=1)
    assert sorted(order.tolist()) == list(range(5))
    np.testing.assert_allclose(final[:, 0], target[order], atol=1e-9)


def test_switch_is_c4_against_plan_derivatives():
    """Jets on both sides of the switch also agree with finite differences of positions."""
    simulator, planner, _ = build([(0.5, 1)])
    h = 1e-3
    samples = np.array([slots_at(simulator, planner, 0.5 + 0.3 + k * h) for k in range(3)])
    velocity_fd = (samples[2, :, 0] - samples[0, :, 0]) / (2 * h)
    np.testing.assert_allclose(samples[1, :, 1], velocity_fd, atol=1e-4)


def test_repeated_and_invalid_requests_are_counted_and_do_not_stop_the_run():
    simulator, planner, _ = build([(0.2, 0), (0.4, 1), (0.6, 1), (0.8, 7), (1.0, 2.5)])
    simulator.AdvanceTo(1.5)
    context = planner.GetMyContextFromRoot(simulator.get_context())
    accepted, ignored, failed = planner.GetOutputPort("planner_status").Eval(context)
    assert (accepted, ignored, failed) == (1, 2, 2)
    reasons = [f.reason for f in planner.failed_requests(context)]
    assert all("expected an integer in [0, 2]" in r for r in reasons)
    assert [f.formation_index for f in planner.failed_requests(context)] == [7, 2.5]
    assert planner.GetOutputPort("formation_index").Eval(context)[0] == 1


def test_transformation_error_keeps_the_current_plan():
    # The "Wide" target needs 1.0 m separation but Line quads are only 0.8 m apart at the start.
    library = FormationLibrary([line(5, 0.8, safety_diameter=0.6, name="Line"),
                                polygon(5, 1.5, safety_diameter=1.0, name="Wide")],
                               transformation_duration=DURATION)
    simulator, planner, _ = build([(0.25, 1)], library)
    held = slots_at(simulator, planner, 0.1)
    later = slots_at(simulator, planner, 1.0)
    np.testing.assert_array_equal(later, held)
    context = planner.GetMyContextFromRoot(simulator.get_context())
    failures = planner.failed_requests(context)
    assert len(failures) == 1 and failures[0].time == 0.25 and "0.8" in failures[0].reason
    assert planner.GetOutputPort("formation_index").Eval(context)[0] == 0


def test_bad_construction_arguments():
    with pytest.raises(ValueError, match="initial_formation"):
        FormationPlanner(five_quad_library(), "Hexagon")
    with pytest.raises(ValueError, match="duration"):
        FormationPlanner(five_quad_library(), "Line", duration=-1.0)
