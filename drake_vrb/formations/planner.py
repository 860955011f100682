"""Formation planner (Sec. IV, Def. 3-5): holds the formation, plans transformations on request.

Every ``period`` an unrestricted update samples the request. A new request for another
formation is served by ``transformation.plan_transformation`` from the slot jets at the tick
where the new transformation starts (derivatives 0..4 -- mid-transformation this is a replan
whose start matches the old plan's jets, so every reference stays C4 across the switch).
Requests for the formation already held or targeted are ignored (counted). If planning fails
(``TransformationError``, or an index that names no formation) the current plan is kept, the
failure is counted and recorded (``failed_requests(context)``), and the run goes on. Several
id increments within one period are one request (only the latest sample is seen). The initial
``last request id`` is ``initial_request_id`` (default 0): ids start at 1.

Planning latency (large swarms). With ``planning_latency`` L = 0 (the default below
``ASYNC_MIN_QUADS`` quads) a request is planned and applied at the tick that samples it. With
L > 0 the new transformation starts at the first tick at least L after the request (the
apply tick, known at the request: the slot jets there are a function of time of the current
plan, so the plan is made from them ahead of time). The plan is made on a worker thread
started at the request (the compiled kernels release the GIL), so the simulation loop goes on
meanwhile; MEANWHILE THE SWARM KEEPS FLYING the current formation, or the current
transformation, and the VRB flies as commanded. At the apply tick the planner takes the plan;
if the worker has not finished it waits for it (the loop stalls: counted in
``late_plans(context)``). Which tick a plan starts at never depends on the wall clock, so a
simulated run is deterministic and a live session replays exactly. A newer request before the
apply tick supersedes the pending one (which counts as ignored); it is planned from the
current plan, as if the superseded one had not come.

Plans live in abstract state as immutable ``PlannerState`` objects replaced (never mutated)
on each accepted request; their ``__deepcopy__`` returns ``self``, because Drake deep-copies
abstract state on every unrestricted update and copying N-quad plans each step would cost
more than the planning itself. The worker's futures are a cache on the system keyed by the
pending request in the Context: a Context without a matching future (a copy, a restored
state) plans at the apply tick instead, with the same result.
"""

import concurrent.futures
import dataclasses
import math
import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_vrb.formations.transformation import TransformationError, plan_transformation
from drake_vrb.math.checks import check_non_negative, check_positive
from drake_vrb.math.layouts import (
    DEFAULT_PERIOD,
    FORMATION_REQUEST_SIZE,
    JET_SIZE,
    LOCAL_JET_SIZE,
    REQUEST_ID,
    REQUESTED_FORMATION,
)


@dataclasses.dataclass(frozen=True)
class FailedRequest:
    """A request that could not be served: when, which, and why."""

    time: float
    request_id: float
    formation_index: float
    reason: str


ASYNC_MIN_QUADS = 1000      # below this, plans are made at the request tick (L = 0)
LATENCY_PER_QUAD = 4e-4     # s per quad of automatic latency above it (2 s at N = 5000)


def automatic_planning_latency(num_quads):
    """The default planning latency (s) for ``num_quads``: 0 below ``ASYNC_MIN_QUADS``, else
    ``LATENCY_PER_QUAD`` x N (about twice the measured time of an interrupted plan)."""
    return 0.0 if num_quads < ASYNC_MIN_QUADS else LATENCY_PER_QUAD * num_quads


@dataclasses.dataclass(frozen=True)
class PendingRequest:
    """A request being planned: it applies at ``apply_time`` from the slot jets ``start_jets``
    ``(N, 5, 3)`` of the plan current at ``request_time``."""

    request_id: float
    formation_index: int
    request_time: float
    apply_time: float
    start_jets: np.ndarray

    def __deepcopy__(self, memo):
        return self


@dataclasses.dataclass(frozen=True)
class PlannerState:
    """Immutable planner state (see module docstring).

    ``slots_at(t)`` gives the ``(N, 5, 3)`` slot jets: the transformation's while it runs
    (``start_time <= t < start_time + duration``), afterwards ``final_jets`` (at rest).
    """

    formation_index: int
    transformation: object
    start_time: float
    final_jets: np.ndarray
    last_request_id: float
    slot_of_quad: np.ndarray = None  # (N,) slot of each quad in formation ``formation_index``
    accepted: int = 0
    ignored: int = 0
    failed: tuple = ()
    pending: PendingRequest = None
    late: tuple = ()  # (apply_time, seconds waited) of plans not ready at their apply tick

    def __deepcopy__(self, memo):
        return self  # immutable: sharing is safe and keeps Drake's per-update copy free

    def transforming(self, t):
        return (self.transformation is not None
                and t < self.start_time + self.transformation.duration)

    def slots_at(self, t):
        if self.transforming(t):
            return self.transformation.jet(max(t - self.start_time, 0.0))
        return self.final_jets


class FormationPlanner(LeafSystem):
    """Holds the formation and runs transformations on request (module docstring).

    .. pydrake_system::

        name: FormationPlanner
        input_ports:
        - formation_request
        output_ports:
        - slot_targets
        - formation_index
        - planner_status
        - slot_assignment

    ``formation_request`` (2): ``[request_id, formation_index]``; a NEW request is signalled
    by request_id increasing (sampled signals cannot carry events). ``slot_targets`` (15N):
    the slot jets r_i^d(t) ``(N, 5, 3)`` (VRB frame, m) at the context time.
    ``formation_index`` (1): the formation held, or being transformed into (a request still
    being planned does not count until its apply tick).
    ``planner_status`` (3): [accepted, ignored, failed] request counts. ``slot_assignment``
    (N): the slot of each quad in formation ``formation_index`` (formation edges join slots;
    map them through this to join quads).

    Args:
        library: ``library.FormationLibrary``; ``formation_index`` indexes ``library.names``.
        initial_formation: name (or index) of the formation held at t = 0 (quad k at slot k).
        duration: s, transformation time T (default: ``library.transformation_duration``).
        period: s, how often requests are sampled (default 1/128).
        initial_request_id: requests count as new only once their id exceeds this.
        planning_latency: s from a request to the start of its transformation, planned
            meanwhile on a worker thread (module doc); default ``library.planning_latency``,
            or if that is None ``automatic_planning_latency(N)``.
    """

    def __init__(self, library, initial_formation, duration=None, period=DEFAULT_PERIOD,
                 initial_request_id=0.0, planning_latency=None):
        super().__init__()
        self.library = library
        try:
            formation = library[initial_formation]
        except (KeyError, IndexError) as error:
            raise ValueError(f"FormationPlanner initial_formation: {error}") from None
        self.duration = float(library.transformation_duration if duration is None else duration)
        if not (np.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"FormationPlanner duration: expected a positive number of seconds, got {duration!r}")
        self.period = check_positive(period, "FormationPlanner period")
        self.num_quads = n = library.num_quads
        if planning_latency is None:
            planning_latency = library.planning_latency
        if planning_latency is None:
            planning_latency = automatic_planning_latency(n)
        self.planning_latency = check_non_negative(planning_latency, "FormationPlanner planning_latency")
        self._futures = {}  # id(PendingRequest) -> (PendingRequest, Future): a cache, see module doc
        self._futures_lock = threading.Lock()
        self._executor = None
        initial = PlannerState(formation_index=library.index(formation.name), transformation=None,
                               start_time=0.0, final_jets=formation.rest_jets(),
                               last_request_id=float(initial_request_id), slot_of_quad=np.arange(n))
        self._request_port = self.DeclareVectorInputPort("formation_request", FORMATION_REQUEST_SIZE)
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._update)
        state_ticket = {self.abstract_state_ticket(self._state_index)}
        self._slot_port = self.DeclareVectorOutputPort(
            "slot_targets", LOCAL_JET_SIZE * n, self._calc_slot_targets,
            prerequisites_of_calc=state_ticket | {self.time_ticket()})
        self._formation_port = self.DeclareVectorOutputPort(
            "formation_index", 1, self._calc_formation_index, prerequisites_of_calc=state_ticket)
        self._status_port = self.DeclareVectorOutputPort(
            "planner_status", 3, self._calc_status, prerequisites_of_calc=state_ticket)
        self._assignment_port = self.DeclareVectorOutputPort(
            "slot_assignment", n, self._calc_slot_assignment, prerequisites_of_calc=state_ticket)

    def get_formation_request_input_port(self):
        return self._request_port

    def get_slot_targets_output_port(self):
        return self._slot_port

    def get_formation_index_output_port(self):
        return self._formation_port

    def get_planner_status_output_port(self):
        return self._status_port

    def get_slot_assignment_output_port(self):
        return self._assignment_port

    # -- pure logic (context free, so it is testable without a simulator) --
    def apply_time(self, t):
        """The tick at which a request sampled at ``t`` starts its transformation."""
        if self.planning_latency == 0:
            return float(t)
        ticks = math.ceil((float(t) + self.planning_latency) / self.period - 1e-9)
        return ticks * self.period

    def handle_request(self, state, t, request_id, formation_index):
        """The PlannerState after sampling ``[request_id, formation_index]`` at time ``t``
        (with a planning latency: the new pending request; ``apply_pending`` applies it)."""
        if not (np.isfinite(request_id) and request_id > state.last_request_id):
            return state
        base = dict(last_request_id=float(request_id))
        index = formation_index
        if not (np.isfinite(index) and float(index).is_integer() and 0 <= index < len(self.library)):
            reason = (f"formation_index {index!r}: expected an integer in [0, {len(self.library) - 1}] "
                      f"(one of {self.library.names})")
            return dataclasses.replace(state, **base, failed=state.failed + (
                FailedRequest(t, float(request_id), float(index), reason),))
        index = int(index)
        if state.pending is not None and index == state.pending.formation_index:
            return dataclasses.replace(state, **base, ignored=state.ignored + 1)
        superseded = 0
        if state.pending is not None:  # a newer request replaces the one being planned
            self._forget(state.pending)
            state = dataclasses.replace(state, pending=None)
            superseded = 1
        if index == state.formation_index:
            return dataclasses.replace(state, **base, ignored=state.ignored + 1 + superseded)
        apply_time = self.apply_time(t)
        pending = PendingRequest(float(request_id), index, float(t), apply_time, state.slots_at(apply_time))
        state = dataclasses.replace(state, **base, ignored=state.ignored + superseded, pending=pending)
        if apply_time > t:
            self._start(pending)
            return state
        return self.apply_pending(state, t)

    def apply_pending(self, state, t):
        """The PlannerState at ``t``: the pending request's plan applied once ``t`` reaches its
        apply tick (waiting for the worker if needed), else ``state``."""
        pending = state.pending
        if pending is None or t < pending.apply_time - 1e-9:
            return state
        waited = time.perf_counter()
        outcome = self._result(pending)
        waited = time.perf_counter() - waited
        asynchronous = pending.apply_time > pending.request_time
        late = state.late + ((pending.apply_time, waited),) if asynchronous and waited > 1e-3 else state.late
        state = dataclasses.replace(state, pending=None, late=late)
        if isinstance(outcome, TransformationError):
            return dataclasses.replace(state, failed=state.failed + (
                FailedRequest(pending.request_time, pending.request_id, float(pending.formation_index),
                              str(outcome)),))
        final = np.zeros((self.num_quads, JET_SIZE, 3))
        final[:, 0] = outcome.jet(outcome.duration)[:, 0]
        return dataclasses.replace(state, formation_index=pending.formation_index, transformation=outcome,
                                   start_time=pending.apply_time, final_jets=final,
                                   accepted=state.accepted + 1,
                                   slot_of_quad=np.asarray(outcome.assignment, dtype=int))

    def _plan(self, pending):
        try:
            return plan_transformation(pending.start_jets, self.library[pending.formation_index], self.duration)
        except TransformationError as error:
            return error

    def _start(self, pending):
        if self._executor is None:
            self._executor = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="formation-planner")
        with self._futures_lock:
            self._futures[id(pending)] = (pending, self._executor.submit(self._plan, pending))

    def _forget(self, pending):
        with self._futures_lock:
            entry = self._futures.pop(id(pending), None)
        if entry is not None:
            entry[1].cancel()

    def _result(self, pending):
        with self._futures_lock:
            entry = self._futures.pop(id(pending), None)
        if entry is None or entry[0] is not pending:
            return self._plan(pending)  # no worker for this Context's request: plan here
        return entry[1].result()

    def _update(self, context, state):
        request = self._request_port.Eval(context)
        current = context.get_abstract_state(self._state_index).get_value()
        t = context.get_time()
        new = self.apply_pending(current, t)
        new = self.handle_request(new, t, request[REQUEST_ID], request[REQUESTED_FORMATION])
        if new is current:
            return EventStatus.DidNothing()
        state.get_mutable_abstract_state(self._state_index).set_value(new)
        return EventStatus.Succeeded()

    def planner_state(self, context):
        """The current PlannerState."""
        return context.get_abstract_state(self._state_index).get_value()

    def failed_requests(self, context):
        """List of FailedRequest (time, request_id, formation_index, reason)."""
        return list(self.planner_state(context).failed)

    def late_plans(self, context):
        """List of (apply_time, seconds the loop waited) for plans not ready at their apply tick."""
        return list(self.planner_state(context).late)

    def _calc_slot_targets(self, context, output):
        slots = self.planner_state(context).slots_at(context.get_time())
        output.SetFromVector(slots.reshape(-1))

    def _calc_formation_index(self, context, output):
        output.SetAtIndex(0, self.planner_state(context).formation_index)

    def _calc_slot_assignment(self, context, output):
        output.SetFromVector(self.planner_state(context).slot_of_quad)

    def _calc_status(self, context, output):
        s = self.planner_state(context)
        output.SetFromVector([s.accepted, s.ignored, len(s.failed)])
