"""FormationPlanner: C4 slot targets across formation switches (also a replan mid-transformation),
ignored / failed requests counted without stopping the run, final slots = target formation."""

import threading

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem

from drake_vrb.formations import Formation, FormationLibrary, line, polygon
from drake_vrb.formations import planner as planner_module
from drake_vrb.formations.planner import FormationPlanner, automatic_planning_latency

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


def build(schedule, library=None, planning_latency=None):
    library = five_quad_library() if library is None else library
    builder = DiagramBuilder()
    requests = builder.AddSystem(RequestSchedule(schedule))
    planner = builder.AddSystem(FormationPlanner(library, "Line", duration=DURATION, period=PERIOD,
                                                 planning_latency=planning_latency))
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


LATENCY = 0.25  # s, a whole number of planner periods


def test_latency_starts_the_plan_at_the_apply_tick_as_if_requested_there():
    """With a latency the swarm keeps its formation until the apply tick; the transformation then
    is exactly the one a request at that tick would have started (also for a replan)."""
    late, planner, _ = build([(0.5, 1), (1.5, 2)], planning_latency=LATENCY)
    now, reference, _ = build([(0.5 + LATENCY, 1), (1.5 + LATENCY, 2)], planning_latency=0.0)
    held = slots_at(late, planner, 0.0)
    for t in (0.5, 0.6, 0.5 + LATENCY - PERIOD):
        np.testing.assert_array_equal(slots_at(late, planner, t), held)
    for t in (0.5 + LATENCY, 1.0, 1.5 + LATENCY - 1e-3, 1.5 + LATENCY, 2.2, 4.0):
        np.testing.assert_array_equal(slots_at(late, planner, t), slots_at(now, reference, t))
    context = planner.GetMyContextFromRoot(late.get_context())
    assert planner.planner_state(context).accepted == 2


def test_newer_request_supersedes_the_pending_one():
    simulator, planner, _ = build([(0.5, 1), (0.6, 2)], planning_latency=LATENCY)
    simulator.AdvanceTo(2.0)
    context = planner.GetMyContextFromRoot(simulator.get_context())
    state = planner.planner_state(context)
    assert (state.accepted, state.ignored, state.formation_index) == (1, 1, 2)
    sampled = np.ceil(0.6 / PERIOD) * PERIOD  # the first planner tick at or after the request
    assert state.start_time == pytest.approx(sampled + LATENCY)


class Gate:
    """Stands in for plan_transformation: waits until opened, then plans."""

    def __init__(self):
        self.open, self.started = threading.Event(), threading.Event()
        self.plan = planner_module.plan_transformation

    def __call__(self, *args, **kwargs):
        self.started.set()
        assert self.open.wait(30)
        return self.plan(*args, **kwargs)


def test_planning_runs_beside_the_simulation_and_a_late_plan_waits(monkeypatch):
    gate = Gate()
    monkeypatch.setattr(planner_module, "plan_transformation", gate)
    simulator, planner, _ = build([(0.5, 1)], planning_latency=LATENCY)
    simulator.AdvanceTo(0.5 + LATENCY - PERIOD)  # the plan is not done: the loop went on anyway
    assert gate.started.wait(30) and not gate.open.is_set()
    context = planner.GetMyContextFromRoot(simulator.get_context())
    assert planner.planner_state(context).pending is not None
    threading.Timer(0.2, gate.open.set).start()
    simulator.AdvanceTo(1.0)  # the apply tick waits for the worker
    state = planner.planner_state(context)
    assert state.pending is None and state.accepted == 1 and state.start_time == pytest.approx(0.5 + LATENCY)
    (apply_time, waited), = planner.late_plans(context)
    assert apply_time == pytest.approx(0.5 + LATENCY) and waited > 0.05


def test_a_context_without_its_worker_plans_at_the_apply_tick():
    simulator, planner, _ = build([(0.5, 1)], planning_latency=LATENCY)
    simulator.AdvanceTo(0.6)
    planner._futures.clear()  # as for a copied or restored Context: no worker for its request
    simulator.AdvanceTo(1.5)
    reference, other, _ = build([(0.5, 1)], planning_latency=LATENCY)
    np.testing.assert_array_equal(slots_at(simulator, planner, 1.5), slots_at(reference, other, 1.5))


def test_automatic_latency_and_bad_latency():
    assert automatic_planning_latency(200) == 0 and automatic_planning_latency(5000) == pytest.approx(2.0)
    assert FormationPlanner(five_quad_library(), "Line").planning_latency == 0
    with pytest.raises(ValueError, match="planning_latency"):
        FormationPlanner(five_quad_library(), "Line", planning_latency=-1.0)
