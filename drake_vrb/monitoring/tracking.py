"""Tracking of the flown swarm: a quad far from its reference ends the run as failed.

A flight whose quads do not follow their references (an impossible command, saturated rotors,
an unstable controller) produces numbers, not a flight: without this check it would "succeed"
with an RMS tracking error of kilometres. :class:`TrackingMonitor` samples the position error
of every quad and raises :class:`TrackingLost` naming the quad, the time and the error as soon
as one exceeds the bound; the run stops there and keeps its outputs (``simulation``).
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import FLAT_OUTPUTS, JET_SIZE, POSITION, STATE_SIZE
from drake_vrb.monitoring.clearance import FlightDiverged

# Entries of the tracking output.
MAX_ERROR, WORST_QUAD, WORST_TIME = range(3)


class TrackingLost(FlightDiverged):
    """A quad's position error exceeded the tracking bound: the flight no longer follows its
    reference."""


def tracking_errors(state, flat_reference, num_quads):
    """``(N,)`` distances (m) between each quad's position (``state`` 12 N) and its reference
    position (``flat_reference`` 20 N, derivative 0)."""
    positions = np.asarray(state).reshape(num_quads, STATE_SIZE)[:, POSITION]
    reference = np.asarray(flat_reference).reshape(num_quads, JET_SIZE, FLAT_OUTPUTS)[:, 0, :3]
    return np.linalg.norm(positions - reference, axis=1)


class TrackingMonitor(LeafSystem):
    """Checks every ``period`` s that each quad is within ``max_error`` of its reference.

    .. pydrake_system::

        name: TrackingMonitor
        input_ports:
        - state
        - flat_reference
        - cooperative (optional)
        output_ports:
        - tracking

    ``state`` (12 N, Drake QuadrotorPlant convention, world, m) and ``flat_reference`` (20 N,
    the composer's flat outputs, ``(N, 5, 4)`` flattened). ``tracking`` (3): [largest position
    error so far (m), the quad that had it, the time (s)]. An error above ``max_error`` raises
    :class:`TrackingLost` from the periodic update (Drake's ``AdvanceTo`` passes it on). A quad
    that is meant to fail (``exempt``: ``(quad, time)`` pairs, from that time on) or that the
    fault detector found failed (``cooperative`` 0) is not held to its reference.
    """

    def __init__(self, num_quads, max_error, period, exempt=()):
        super().__init__()
        self._num_quads = check_num_quads(num_quads, "TrackingMonitor")
        self.max_error = check_positive(max_error, "TrackingMonitor max_error (m)")
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * self._num_quads)
        self._reference_port = self.DeclareVectorInputPort("flat_reference", JET_SIZE * FLAT_OUTPUTS * self._num_quads)
        self._cooperative_port = self.DeclareVectorInputPort("cooperative", self._num_quads)
        self.exempt = [(int(quad), float(time)) for quad, time in exempt]
        index = self.DeclareDiscreteState(np.array([0.0, -1.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(check_positive(period, "TrackingMonitor period"), 0.0, self._check)
        self._tracking_port = self.DeclareStateOutputPort("tracking", index)

    def get_state_input_port(self):
        return self._state_port

    def get_flat_reference_input_port(self):
        return self._reference_port

    def get_cooperative_input_port(self):
        return self._cooperative_port

    def get_tracking_output_port(self):
        return self._tracking_port

    def _check(self, context, discrete_state):
        errors = tracking_errors(self._state_port.Eval(context), self._reference_port.Eval(context), self._num_quads)
        t = context.get_time()
        for quad, time in self.exempt:
            if t >= time:
                errors[quad] = 0.0
        if self._cooperative_port.HasValue(context):
            errors[self._cooperative_port.Eval(context) < 0.5] = 0.0
        quad = int(np.argmax(errors))
        if not np.isfinite(errors[quad]):
            raise FlightDiverged(f"TrackingMonitor: the state of quad {quad} is not finite at t = {t:.4f} s: "
                                 f"the flight diverged (check rotor_saturation_steps and the gains)")
        if errors[quad] > self.max_error:
            raise TrackingLost(f"quad {quad} is {errors[quad]:.4g} m from its reference at t = {t:.4f} s "
                               f"(bound {self.max_error:g} m, the scenario's max_tracking_error): the swarm no "
                               f"longer follows its reference (saturated rotors? an impossible command?)")
        previous = context.get_discrete_state(0).get_value()
        if errors[quad] > previous[MAX_ERROR]:
            discrete_state.get_mutable_vector(0).set_value([errors[quad], quad, t])
