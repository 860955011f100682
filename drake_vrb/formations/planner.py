"""Formation planner (Sec. IV, Def. 3-5): holds the formation, plans transformations on request.

Every ``period`` an unrestricted update samples the request. A new request for another
formation starts ``transformation.plan_transformation`` from the CURRENT slot jets at the update
time (derivatives 0..4 -- mid-transformation this is a replan whose start matches the old
plan's jets, so every reference stays C4 across the switch); the transformation's start time
is the update time. Requests for the formation already held or targeted are ignored (counted).
If planning fails (``TransformationError``, or an index that names no formation) the current
plan is kept, the failure is counted and recorded (``failed_requests(context)``), and the run
goes on. Several id increments within one period are one request (only the latest sample is
seen). The initial ``last request id`` is ``initial_request_id`` (default 0): ids start at 1.

Plans live in abstract state as immutable ``PlannerState`` objects replaced (never mutated)
on each accepted request; their ``__deepcopy__`` returns ``self``, because Drake deep-copies
abstract state on every unrestricted update and copying N-quad plans each step would cost
more than the planning itself.
"""

import dataclasses

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_vrb.formations.transformation import TransformationError, plan_transformation
from drake_vrb.math.checks import check_positive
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
    ``formation_index`` (1): the formation held, or being transformed into.
    ``planner_status`` (3): [accepted, ignored, failed] request counts. ``slot_assignment``
    (N): the slot of each quad in formation ``formation_index`` (formation edges join slots;
    map them through this to join quads).

    Args:
        library: ``library.FormationLibrary``; ``formation_index`` indexes ``library.names``.
        initial_formation: name (or index) of the formation held at t = 0 (quad k at slot k).
        duration: s, transformation time T (default: ``library.transformation_duration``).
        period: s, how often requests are sampled (default 1/128).
        initial_request_id: requests count as new only once their id exceeds this.
    """

    def __init__(self, library, initial_formation, duration=None, period=DEFAULT_PERIOD,
                 initial_request_id=0.0):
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
    def handle_request(self, state, t, request_id, formation_index):
        """The PlannerState after sampling ``[request_id, formation_index]`` at time ``t``."""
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
        if index == state.formation_index:
            return dataclasses.replace(state, **base, ignored=state.ignored + 1)
        start = state.slots_at(t)
        try:
            transformation = plan_transformation(start, self.library[index], self.duration)
        except TransformationError as error:
            return dataclasses.replace(state, **base, failed=state.failed + (
                FailedRequest(t, float(request_id), float(index), str(error)),))
        final = np.zeros((self.num_quads, JET_SIZE, 3))
        final[:, 0] = transformation.jet(transformation.duration)[:, 0]
        return dataclasses.replace(state, **base, formation_index=index, transformation=transformation,
                                   start_time=float(t), final_jets=final, accepted=state.accepted + 1,
                                   slot_of_quad=np.asarray(transformation.assignment, dtype=int))

    def _update(self, context, state):
        request = self._request_port.Eval(context)
        current = context.get_abstract_state(self._state_index).get_value()
        new = self.handle_request(current, context.get_time(), request[REQUEST_ID],
                                  request[REQUESTED_FORMATION])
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
