"""``MavlinkSwarm``: N MAVLink vehicles as one system of the swarm diagram, in the place of the
plant (and of the controller, which now runs on board each vehicle).

Its input is the flat reference the composer makes (20 N), its output the swarm state (12 N, the
plant's port) measured by the vehicles' telemetry, so everything downstream -- clearance
monitor, logs, replay, Meshcat -- works unchanged on measured states. Every ``period`` it reads
the links, updates the state of every vehicle that reported, and streams to each vehicle one
SET_POSITION_TARGET_LOCAL_NED with the reference's position, velocity and acceleration
(feed-forward) and yaw, addressed by system id.

A vehicle whose telemetry stops for ``loss_timeout`` wall seconds, or that leaves OFFBOARD /
GUIDED by itself (its stream-loss failsafe, a pilot taking over), is lost: it is reported, its
state holds its last known values, and with ``on_loss="continue"`` the others are kept out of a
vertical cylinder of ``keep_out_radius`` around its last position (their targets are pushed out
radially, velocity and acceleration toward it removed; every adjusted target is counted); with
``on_loss="land"`` the flight stops (:class:`VehicleLost`) so that the session lands everyone.
The lost vehicle's own stream-loss failsafe (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT) is what
it does meanwhile.

Time: the diagram runs on the vehicles' clock. Each update at simulated time t waits (reading
the links) until the vehicles' clock (``SwarmLink.vehicle_time`` of the first vehicle still
reporting) has advanced t since the start, so references and their velocity feed-forward are in
the vehicles' seconds whether they are real (the wall clock) or simulated K times faster. When
the diagram falls behind the vehicles' clock (a loaded computer), it runs unpaced until it has
caught up, and meanwhile each vehicle is sent the reference where it is due now: the flat
reference's degree-4 Taylor expansion ``lag`` s ahead (at most ``max_lead``). Run the simulator
unpaced (``realtime=False``).
"""

import logging
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_vrb.math.checks import check_positive
from drake_vrb.math.jets import evaluate_taylor
from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, FLAT_YAW, JET_SIZE, STATE_SIZE
from drake_vrb.monitoring.clearance import FlightDiverged

logger = logging.getLogger("drake_vrb.vehicles")

ON_LOSS = ("continue", "land")


class VehicleLost(FlightDiverged):
    """A vehicle's telemetry stopped and the session is set to land everyone."""


def keep_out(positions, velocities, accelerations, centres, radius):
    """Targets pushed out of vertical cylinders of ``radius`` about ``centres`` ``(M, 2)`` (xy).

    Returns ``(positions, velocities, accelerations, adjusted (N,) bool)``: a target inside a
    cylinder moves radially to its surface and loses the velocity and acceleration components
    that point inward; targets outside are unchanged.
    """
    p, v, a = (np.array(x, dtype=float) for x in (positions, velocities, accelerations))
    adjusted = np.zeros(len(p), dtype=bool)
    for centre in np.asarray(centres, dtype=float).reshape(-1, 2):
        offset = p[:, :2] - centre
        distance = np.linalg.norm(offset, axis=1)
        inside = distance < radius
        if not inside.any():
            continue
        outward = np.where(distance[:, None] > 1e-9, offset / np.maximum(distance, 1e-9)[:, None], [1.0, 0.0])
        p[inside, :2] = centre + radius * outward[inside]
        for vector in (v, a):
            radial = np.einsum("ij,ij->i", vector[:, :2], outward)
            inward = inside & (radial < 0)
            vector[inward, :2] -= radial[inward, None] * outward[inward]
        adjusted |= inside
    return p, v, a, adjusted


class MavlinkSwarm(LeafSystem):
    """N MAVLink vehicles in place of the swarm plant (module docstring).

    .. pydrake_system::

        name: MavlinkSwarm
        input_ports:
        - flat_reference
        output_ports:
        - state
        - vehicle_status

    ``flat_reference`` (20N): the ``(N, 5, 4)`` flat-output jets (world frame ENU, m and rad),
    quad-major. ``state`` (12N): ``(N, 12)`` Drake quadrotor states from telemetry (world frame;
    a lost vehicle's holds its last values). ``vehicle_status`` (N): 1 for a vehicle whose
    telemetry is current, 0 for a lost one. Both outputs are discrete state.

    Args:
        link: a ``ground_link.SwarmLink`` that has discovered the vehicles.
        system_ids: ``(N,)`` system id of the vehicle that flies quad i of the diagram.
        period: s (the vehicles' clock) between link updates.
        loss_timeout: wall s without telemetry before a vehicle counts as lost.
        on_loss: ``"continue"`` or ``"land"``.
        keep_out_radius: m around a lost vehicle's last position.
        max_lead: s the references may be sent ahead of the diagram's time (see above).
    """

    def __init__(self, link, system_ids, period, loss_timeout=1.0, on_loss="continue", keep_out_radius=1.0,
                 max_lead=0.25):
        super().__init__()
        if on_loss not in ON_LOSS:
            raise ValueError(f"on_loss: expected one of {ON_LOSS}, got {on_loss!r}")
        self.link = link
        self.system_ids = [int(i) for i in system_ids]
        self.num_quads = n = len(self.system_ids)
        self.period = check_positive(period, "MavlinkSwarm period")
        self.loss_timeout = check_positive(loss_timeout, "MavlinkSwarm loss_timeout")
        self.keep_out_radius = check_positive(keep_out_radius, "MavlinkSwarm keep_out_radius")
        self.on_loss = on_loss
        self.max_lead = float(max_lead)
        self.lost_log = []  # (simulated t, system id, last position, reason): I/O record for the report
        self._clock_start = {}  # system id -> its vehicle time at the start (I/O bookkeeping)
        self.pacing_timeouts = 0
        self.lags = []  # vehicle clock minus simulated time at every update (s)
        self._flat_port = self.DeclareVectorInputPort("flat_reference", FLAT_SIZE * n)
        self._state_index = self.DeclareDiscreteState(STATE_SIZE * n)
        self._status_index = self.DeclareDiscreteState(np.ones(n))
        self._adjusted_index = self.DeclareDiscreteState(1)
        self._state_port = self.DeclareStateOutputPort("state", self._state_index)
        self._status_port = self.DeclareStateOutputPort("vehicle_status", self._status_index)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)

    def get_flat_reference_input_port(self):
        return self._flat_port

    def get_state_output_port(self):
        return self._state_port

    def get_vehicle_status_output_port(self):
        return self._status_port

    def _measured(self):
        """``(N, 12)`` latest telemetry (NaN rows where incomplete) and ``(N,)`` ages (wall s)."""
        states = np.full((self.num_quads, STATE_SIZE), np.nan)
        ages = np.empty(self.num_quads)
        for i, system_id in enumerate(self.system_ids):
            state = self.link.world_state(system_id)
            if state is not None:
                states[i] = state
            ages[i] = self.link.age(system_id)
        return states, ages

    def _initialize(self, context, discrete_state):
        self.link.poll()
        states, _ = self._measured()
        missing = [self.system_ids[i] for i in np.flatnonzero(np.isnan(states).any(axis=1))]
        if missing:
            raise RuntimeError(f"MavlinkSwarm: no position and attitude yet from vehicles {missing}")
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(states.reshape(-1))
        self._clock_start = {i: self.link.vehicle_time(i) for i in self.system_ids}
        return EventStatus.Succeeded()

    def _wait_for_vehicles(self, t, status):
        """Block (reading the links) until the vehicles' clock has advanced ``t`` s since the
        start; returns how far it is ahead of ``t`` (s, >= 0 when the diagram is behind)."""
        live = [self.system_ids[i] for i in np.flatnonzero(status > 0.5)]
        if not live:
            return 0.0
        clock = live[0]
        deadline = time.monotonic() + 2.0 * self.loss_timeout
        while self.link.vehicle_time(clock) - self._clock_start[clock] < t:
            if time.monotonic() > deadline:
                self.pacing_timeouts += 1
                break
            self.link.poll(timeout=0.002)
        lag = self.link.vehicle_time(clock) - self._clock_start[clock] - t
        self.lags.append(lag)
        return lag

    def _update(self, context, discrete_state):
        t = context.get_time()
        state = context.get_discrete_state(self._state_index).get_value().reshape(self.num_quads, STATE_SIZE).copy()
        status = context.get_discrete_state(self._status_index).get_value().copy()
        lag = self._wait_for_vehicles(t, status)
        measured, ages = self._measured()
        for i in np.flatnonzero(status > 0.5):
            record = self.link.vehicles[self.system_ids[i]]
            if ages[i] < self.loss_timeout and record.offboard:
                continue
            why = (f"no telemetry for {ages[i]:.1f} s" if not ages[i] < self.loss_timeout
                   else f"left offboard control (now {record.mode}{': ' + record.last_text() if record.texts else ''})")
            status[i] = 0.0
            self.link.forget_target(self.system_ids[i])
            self.lost_log.append((t, self.system_ids[i], state[i, :3].tolist(), why))
            logger.warning("vehicle %d lost at t = %.2f s, last seen at %s: %s", self.system_ids[i], t,
                           np.round(state[i, :3], 2).tolist(), why)
            if self.on_loss == "land":
                raise VehicleLost(f"vehicle {self.system_ids[i]} lost: {why}")
        live = (status > 0.5) & ~np.isnan(measured).any(axis=1)
        state[live] = measured[live]

        flat = self._flat_port.Eval(context).reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS)
        if lag > 0.0:
            flat = evaluate_taylor(flat, min(lag, self.max_lead))
        p, v, a = flat[:, 0, :3], flat[:, 1, :3], flat[:, 2, :3]
        lost = status < 0.5
        adjusted = np.zeros(self.num_quads, dtype=bool)
        if lost.any():
            p, v, a, adjusted = keep_out(p, v, a, state[lost, :2], self.keep_out_radius)
            adjusted &= ~lost
        for i in np.flatnonzero(~lost):
            self.link.send_target(self.system_ids[i], p[i], v[i], a[i], flat[i, 0, FLAT_YAW])
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(state.reshape(-1))
        discrete_state.get_mutable_vector(self._status_index).SetFromVector(status)
        count = context.get_discrete_state(self._adjusted_index).get_value()
        discrete_state.get_mutable_vector(self._adjusted_index).SetFromVector(count + adjusted.sum())

    def diagnostics(self, context):
        """Counters for the run's summary (``diagram.diagnostics`` adds them): targets moved out
        of a lost vehicle's keep-out cylinder, the vehicles lost (when, where, why) and how far
        the diagram ran behind the vehicles' clock."""
        lags = np.array(self.lags)
        return {"adjusted_targets": int(context.get_discrete_state(self._adjusted_index).get_value()[0]),
                "lost_vehicles": [{"system_id": i, "t": t, "last_position": p, "reason": why}
                                  for t, i, p, why in self.lost_log],
                "clock_lag_median": float(np.median(lags)) if lags.size else None,
                "clock_lag_max": float(lags.max()) if lags.size else None,
                "pacing_timeouts": self.pacing_timeouts}
