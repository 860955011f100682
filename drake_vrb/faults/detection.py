"""Seeing a quad fail, and holding it out of the others' way.

:class:`FaultDetector` compares every quad's (estimated) position and velocity with the
reference it was commanded (the safety layer's output): a quad farther than
``fault_detection.error`` or off its reference's velocity by ``velocity_error`` for
``fault_detection.time`` s, or whose link is lost, has failed. From that tick on it is no longer
part of the swarm (``cooperative`` 0: the safety layer stops certifying pairs with it) but an
uncooperative moving obstacle: a keep-out sphere of its body's radius at its estimated
position, swept over everything it can reach within the safety layer's horizon from its
estimated velocity and acceleration (so a falling quad's keep-out reaches down along its fall,
:mod:`drake_vrb.geometry.movers`). A quad whose link is lost holds its last state: its keep-out
sits where it was last seen with the reach of its stopping distance plus ``lost_drift`` (its own
failsafe holds it there). Once failed, a quad stays failed.
"""

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.faults.config import MIN_ERROR
from drake_vrb.geometry.movers import (
    ACCELERATION,
    EXTRA_REACH,
    MOTION_SIZE,
    PARKED,
    POSITION,
    SEEN,
    STATUS_SIZE,
    VELOCITY,
    MovingRow,
)
from drake_vrb.geometry.shapes import ShapeSpec
from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, STATE_SIZE
from drake_vrb.math.ports import vector_view

STOPPING_DECELERATION = 2.0   # m/s^2: a lost vehicle's own failsafe brakes at least this hard
LOST_DRIFT = 1.0              # m a lost vehicle's position hold may drift from where it was last seen


def keep_out_rows(count, quad_radius, acceleration_error):
    """``[(ShapeSpec, MovingRow)]`` of ``count`` keep-out rows for failed quads of body radius
    ``quad_radius`` (m): spheres, their reach from their measured acceleration within
    ``acceleration_error`` (m/s^2)."""
    sphere = ShapeSpec("sphere", np.zeros(3), np.eye(3), np.array([quad_radius, 0.0, 0.0]), name="failed quad")
    return [(sphere, MovingRow(np.eye(3), True, float(acceleration_error))) for _ in range(count)]


class FaultDetector(LeafSystem):
    """Detects failed quads and places their keep-outs (module docstring).

    .. pydrake_system::

        name: FaultDetector
        input_ports:
        - state
        - flat_reference
        - vehicle_status (optional)
        output_ports:
        - cooperative
        - keep_out_motion
        - keep_out_status
        - detections

    ``state`` (12 N, the quads' estimated state, Drake's convention); ``flat_reference`` (20 N)
    the references they were commanded; ``vehicle_status`` (N, optional: 1 reporting, 0 link
    lost). Outputs, updated every ``period``: ``cooperative`` (N: 1 healthy, 0 failed);
    ``keep_out_motion`` (12 F) and ``keep_out_status`` (4 F) of the F keep-out rows, in
    ``geometry.movers.MovingObstacles``' layout (a free row is parked); ``detections`` (N): the
    time each quad was found failed, or -1.

    Args:
        num_quads: N.
        detection: ``faults.config.FaultDetection``.
        rows: F, the keep-out rows.
        period: s.
    """

    def __init__(self, num_quads, detection, rows, period):
        super().__init__()
        self.num_quads = n = int(num_quads)
        self.detection, self.rows, self.period = detection, int(rows), float(period)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._reference_port = self.DeclareVectorInputPort("flat_reference", FLAT_SIZE * n)
        self._status_port = self.DeclareVectorInputPort("vehicle_status", n)
        # per quad: seconds over the error, detection time (-1), its keep-out row (-1)
        quads = np.concatenate([np.zeros(n), -np.ones(n), -np.ones(n)])
        motion = np.zeros((self.rows, MOTION_SIZE))
        motion[:, POSITION] = PARKED
        self._quads = self.DeclareDiscreteState(quads)
        self._cooperative = self.DeclareDiscreteState(np.ones(n))
        self._motion = self.DeclareDiscreteState(motion.reshape(-1))
        self._row_status = self.DeclareDiscreteState(np.zeros(self.rows * STATUS_SIZE))
        self._velocity = self.DeclareDiscreteState(np.zeros(self.rows * 3))   # (for the acceleration)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._cooperative_port = self.DeclareStateOutputPort("cooperative", self._cooperative)
        self._motion_port = self.DeclareStateOutputPort("keep_out_motion", self._motion)
        self._row_status_port = self.DeclareStateOutputPort("keep_out_status", self._row_status)
        self._detections_port = self.DeclareVectorOutputPort(
            "detections", n, lambda context, out: out.SetFromVector(self._table(context)[1]),
            prerequisites_of_calc={self.discrete_state_ticket(self._quads)})

    def get_state_input_port(self):
        return self._state_port

    def get_flat_reference_input_port(self):
        return self._reference_port

    def get_vehicle_status_input_port(self):
        return self._status_port

    def get_cooperative_output_port(self):
        return self._cooperative_port

    def get_keep_out_motion_output_port(self):
        return self._motion_port

    def get_keep_out_status_output_port(self):
        return self._row_status_port

    def get_detections_output_port(self):
        return self._detections_port

    def _table(self, context):
        return context.get_discrete_state(self._quads).get_value().reshape(3, self.num_quads)

    def _update(self, context, discrete_state):
        n, t = self.num_quads, context.get_time()
        over, detected, row_of = self._table(context).copy()
        state = vector_view(self._state_port, context).reshape(n, STATE_SIZE)
        reference = vector_view(self._reference_port, context).reshape(n, -1, FLAT_OUTPUTS)[:, :2, :3]
        lost = (self._status_port.Eval(context) < 0.5) if self._status_port.HasValue(context) else np.zeros(n, bool)
        error = np.sqrt(((state[:, :3] - reference[:, 0]) ** 2).sum(1))
        velocity_error = np.sqrt(((state[:, 6:9] - reference[:, 1]) ** 2).sum(1))
        off = (error > (self.detection.error or MIN_ERROR)) | (velocity_error > self.detection.velocity_error)
        over = np.where(off, over + self.period, 0.0)
        failing = (detected < 0) & ((over >= self.detection.time - 1e-12) | lost | ~np.isfinite(error))
        if failing.any():
            detected[failing] = t
            taken = set(row_of[row_of >= 0].astype(int))
            free = [r for r in range(self.rows) if r not in taken]
            for i in np.flatnonzero(failing):
                if free:
                    row_of[i] = free.pop(0)
            discrete_state.get_mutable_vector(self._cooperative).set_value((detected < 0).astype(float))
        discrete_state.get_mutable_vector(self._quads).set_value(np.concatenate([over, detected, row_of]))
        tracked = np.flatnonzero(row_of >= 0)
        if tracked.size == 0:   # (a state group not written keeps its value: most ticks end here)
            return
        motion = context.get_discrete_state(self._motion).get_value().reshape(self.rows, MOTION_SIZE).copy()
        status = context.get_discrete_state(self._row_status).get_value().reshape(self.rows, STATUS_SIZE).copy()
        previous = context.get_discrete_state(self._velocity).get_value().reshape(self.rows, 3).copy()
        for i in tracked:
            r = int(row_of[i])
            p, v = state[i, :3], state[i, 6:9]
            if not np.all(np.isfinite(p)):
                continue
            motion[r, POSITION] = p
            if lost[i]:         # held at its last state: it stops within its stopping distance
                motion[r, VELOCITY] = motion[r, ACCELERATION] = 0.0
                status[r, EXTRA_REACH] = float(v @ v) / (2.0 * STOPPING_DECELERATION) + LOST_DRIFT
            else:
                motion[r, ACCELERATION] = (v - previous[r]) / self.period if status[r, SEEN] else 0.0
                motion[r, VELOCITY] = v
                status[r, EXTRA_REACH] = 0.0
            previous[r], status[r, SEEN] = v, 1.0
        discrete_state.get_mutable_vector(self._motion).set_value(motion.reshape(-1))
        discrete_state.get_mutable_vector(self._row_status).set_value(status.reshape(-1))
        discrete_state.get_mutable_vector(self._velocity).set_value(previous.reshape(-1))
