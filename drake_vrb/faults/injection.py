"""Faults injected into a simulated swarm (``faults.config``): two systems around the controller.

* :class:`ReferenceFaults`, between the safety layer and the controller: from its fault's time
  a frozen, unresponsive or drifting quad flies a reference of its own instead of the swarm's
  (captured at the first tick at or after that time);
* :class:`RotorFaults`, between the controller and the plant: a quad that lost motors gets no
  thrust from them, and none at all after its flight termination.

The rest of the swarm learns of a failure only as a real one would: from the failed quad's
tracking error, through ``faults.detection.FaultDetector``.
"""

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, JET_SIZE, ROTOR_COUNT, STATE_SIZE

REFERENCE_KINDS = ("frozen", "unresponsive", "drifting")


def faulty_reference(fault, captured, t):
    """``(5, 4)`` the flat outputs [x, y, z, yaw] (derivatives 0..4) a failed quad flies at
    time ``t`` from its reference ``captured`` ``(5, 4)`` at its fault time ``fault.time``."""
    out = np.zeros((JET_SIZE, FLAT_OUTPUTS))
    out[0] = captured[0]
    elapsed = max(t - fault.time, 0.0)
    if fault.kind == "unresponsive":
        velocity = captured[1, :3]
        if elapsed < fault.duration:
            out[0, :3] += velocity * elapsed
            out[1, :3] = velocity
        else:
            out[0, :3] += velocity * fault.duration
    elif fault.kind == "drifting":
        velocity = fault.drift_speed * fault.direction()
        out[0, :3] += velocity * elapsed
        out[1, :3] = velocity
    return out


class ReferenceFaults(LeafSystem):
    """The failed quads' own references (module docstring).

    .. pydrake_system::

        name: ReferenceFaults
        input_ports:
        - flat_reference
        output_ports:
        - flat_reference

    ``flat_reference`` (20 N) in: the safety layer's ``(N, 5, 4)`` flat outputs; out: the same,
    with each frozen / unresponsive / drifting quad's rows replaced from its fault's time on.
    Each is captured by a periodic update (``period``) at the first tick at or after its time.
    """

    def __init__(self, num_quads, faults, period):
        super().__init__()
        self.num_quads = n = int(num_quads)
        self.faults = [f for f in faults if f.kind in REFERENCE_KINDS]
        self._in = self.DeclareVectorInputPort("flat_reference", FLAT_SIZE * n)
        # per fault: captured (1/0) and the captured (5, 4) reference
        self._captured = self.DeclareDiscreteState(np.zeros(len(self.faults) * (1 + FLAT_SIZE)))
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._capture)
        self._out = self.DeclareVectorOutputPort(
            "flat_reference", BasicVector(FLAT_SIZE * n), self._calc,
            prerequisites_of_calc={self._in.ticket(), self.time_ticket(), self.discrete_state_ticket(self._captured)})

    def get_flat_reference_input_port(self):
        return self._in

    def get_flat_reference_output_port(self):
        return self._out

    def _table(self, context):
        return context.get_discrete_state(self._captured).get_value().reshape(len(self.faults), 1 + FLAT_SIZE)

    def _capture(self, context, discrete_state):
        table = self._table(context).copy()
        flat = self._in.Eval(context).reshape(self.num_quads, FLAT_SIZE)
        for k, fault in enumerate(self.faults):
            if not table[k, 0] and context.get_time() >= fault.time - 1e-12:
                table[k, 0], table[k, 1:] = 1.0, flat[fault.quad]
        discrete_state.get_mutable_vector(self._captured).set_value(table.reshape(-1))

    def _calc(self, context, output):
        flat = self._in.Eval(context).reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS).copy()
        t = context.get_time()
        for fault, row in zip(self.faults, self._table(context)):
            if row[0]:
                flat[fault.quad] = faulty_reference(fault, row[1:].reshape(JET_SIZE, FLAT_OUTPUTS), t)
        output.SetFromVector(flat.reshape(-1))


TERMINATION_TILT = np.radians(60.0)   # PX4's FD_FAIL_R / FD_FAIL_P default: an attitude failure


def rotor_mask(faults, num_quads, t):
    """``(N, 4)`` 1 where a rotor still turns at time ``t``, 0 where a motor_loss fault stopped it
    (all four after the flight termination)."""
    mask = np.ones((num_quads, ROTOR_COUNT))
    for fault in faults:
        if fault.kind == "motor_loss" and t >= fault.time:
            mask[fault.quad, fault.rotors] = 0.0
            if t >= fault.time + fault.termination_delay:
                mask[fault.quad] = 0.0
    return mask


class RotorFaults(LeafSystem):
    """Motors lost (module docstring).

    .. pydrake_system::

        name: RotorFaults
        input_ports:
        - rotor_thrusts
        - state
        output_ports:
        - rotor_thrusts
        - held

    ``rotor_thrusts`` (4 N) in: the controller's rotor commands; out: the same, zero for the
    rotors a motor_loss fault stopped (:func:`rotor_mask`). ``state`` (12 N) the plant's;
    ``held`` (N), the plant's ``held`` input: 2 for a quad whose flight was terminated (its
    ``termination_delay`` passed, or it tilted beyond ``TERMINATION_TILT``, as PX4's failure
    detector terminates at FD_FAIL_R / FD_FAIL_P), falling freely; 1 once its body reached
    ``ground`` (z, m): it lies there.
    """

    def __init__(self, num_quads, faults, quad_radius, ground=0.0):
        super().__init__()
        self.num_quads = n = int(num_quads)
        self.faults = [f for f in faults if f.kind == "motor_loss"]
        self.floor = float(ground) + float(quad_radius)
        self._in = self.DeclareVectorInputPort("rotor_thrusts", ROTOR_COUNT * n)
        self._state = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._out = self.DeclareVectorOutputPort(
            "rotor_thrusts", BasicVector(ROTOR_COUNT * n), self._calc,
            prerequisites_of_calc={self._in.ticket(), self.time_ticket()})
        self._held = self.DeclareVectorOutputPort(
            "held", BasicVector(n), self._calc_held, prerequisites_of_calc={self._state.ticket(), self.time_ticket()})

    def get_rotor_thrusts_input_port(self):
        return self._in

    def get_rotor_thrusts_output_port(self):
        return self._out

    def get_state_input_port(self):
        return self._state

    def get_held_output_port(self):
        return self._held

    def _calc_held(self, context, output):
        held = np.zeros(self.num_quads)
        state = self._state.Eval(context).reshape(self.num_quads, STATE_SIZE)
        t = context.get_time()
        for fault in self.faults:
            q = fault.quad
            tilted = max(abs(state[q, 3]), abs(state[q, 4])) > TERMINATION_TILT
            if t >= fault.time and (t >= fault.time + fault.termination_delay or tilted):
                held[q] = 1.0 if state[q, 2] <= self.floor else 2.0
        output.SetFromVector(held)

    def _calc(self, context, output):
        thrusts = self._in.Eval(context)
        mask = rotor_mask(self.faults, self.num_quads, context.get_time())
        output.SetFromVector(thrusts * mask.reshape(-1))
