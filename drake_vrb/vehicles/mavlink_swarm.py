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
vertical cylinder of ``keep_out_radius`` around its last position (they go round it on their
side, :func:`keep_out`; every adjusted target is counted); with
``on_loss="land"`` the flight stops (:class:`VehicleLost`) so that the session lands everyone.
The lost vehicle's own stream-loss failsafe (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT) is what
it does meanwhile.

Time: the diagram runs on the vehicles' clock. Each update at simulated time t waits (reading
the links) until the vehicles' clock (``SwarmLink.vehicle_time`` of the first vehicle still
reporting) has advanced t since the start, so references and their velocity feed-forward are in
the vehicles' seconds whether they are real (the wall clock) or simulated K times faster. When
the diagram falls behind the vehicles' clock (a loaded computer stalls it), it catches up at
most ``catch_up`` (10 %) faster than that clock, never in a burst, and the velocity and
acceleration feed-forward are scaled by the pace r (simulated seconds per vehicle second over the
last few updates) and r^2, so that they stay those of the motion the vehicles are actually sent.
Run the simulator unpaced (``realtime=False``).
"""

import collections
import logging
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_vrb.math.checks import check_positive
from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, FLAT_YAW, JET_SIZE, STATE_SIZE
from drake_vrb.monitoring.clearance import FlightDiverged

logger = logging.getLogger("drake_vrb.vehicles")

ON_LOSS = ("continue", "land")
PACE_UPDATES = 6  # the pace is measured over this many updates (a tenth of a second at 50 Hz)
KEEP_OUT_LEAD = 0.5  # s of arc a keep-out target leads the vehicle by


class VehicleLost(FlightDiverged):
    """A vehicle was lost (its telemetry stopped, or it left offboard control) and the session
    is set to land everyone."""


def _crosses_disc(start, end, centre, radius):
    """True where the segment start-end (``(N, 2)``) passes within ``radius`` of ``centre``."""
    d = end - start
    length2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    u = np.clip(np.einsum("ij,ij->i", centre - start, d) / length2, 0.0, 1.0)
    return np.linalg.norm(start + u[:, None] * d - centre, axis=1) < radius



def keep_out(positions, velocities, accelerations, vehicles, centres, radius, speed):
    """Targets kept out of vertical cylinders of ``radius`` about ``centres`` ``(M, 2)``.

    A target that lies in a cylinder, or that a vehicle (at ``vehicles``, ``(N, 2)`` xy) would
    reach only through it, is replaced by a point on the cylinder's surface: from the vehicle's
    bearing, turned toward the target's (the shorter way; counter-clockwise when they are nearly
    opposite) by the arc the vehicle flies at ``speed`` m/s in :data:`KEEP_OUT_LEAD` s, moving
    along the surface at that speed (velocity and centripetal acceleration fed forward, slowing
    over the last half second of arc). The vehicle goes round the cylinder on its own side and
    rejoins its reference once the way is clear; a radial projection would flip to the far side
    when the reference passes the centre and lead the vehicle straight through. Heights and
    vertical motion are unchanged.

    Returns ``(positions, velocities, accelerations, adjusted (N,) bool)``.
    """
    p, v, a = (np.array(x, dtype=float) for x in (positions, velocities, accelerations))
    vehicles = np.asarray(vehicles, dtype=float).reshape(-1, 2)
    adjusted = np.zeros(len(p), dtype=bool)
    for centre in np.asarray(centres, dtype=float).reshape(-1, 2):
        blocked = (np.linalg.norm(p[:, :2] - centre, axis=1) < radius) | _crosses_disc(vehicles, p[:, :2], centre,
                                                                                      radius)
        if not blocked.any():
            continue
        here = np.arctan2(*(vehicles[blocked] - centre).T[::-1])
        there = np.arctan2(*(p[blocked, :2] - centre).T[::-1])
        turn = (there - here + np.pi) % (2 * np.pi) - np.pi
        # Nearly opposite: the shorter way is a coin toss that would flip from one update to the
        # next; go counter-clockwise (as the vehicle turns, the choice only gets clearer).
        turn = np.where(np.abs(turn) > 0.9 * np.pi, np.abs(turn), turn)
        lead = speed * KEEP_OUT_LEAD / radius
        bearing = here + np.clip(turn, -lead, lead)
        radial = np.c_[np.cos(bearing), np.sin(bearing)]
        tangential = np.sign(turn)[:, None] * np.c_[-radial[:, 1], radial[:, 0]]
        pace = speed * np.minimum(1.0, np.abs(turn) / lead)
        p[blocked, :2] = centre + radius * radial
        v[blocked, :2] = pace[:, None] * tangential
        a[blocked, :2] = -(pace ** 2 / radius)[:, None] * radial
        adjusted |= blocked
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
        keep_out_speed: m/s at which a vehicle goes round a lost one (``keep_out``).
        catch_up: how much faster than the vehicles' clock the diagram may run to catch up after
            it fell behind (0.1: 10 %).
    """

    def __init__(self, link, system_ids, period, loss_timeout=1.0, on_loss="continue", keep_out_radius=1.0,
                 keep_out_speed=0.5, catch_up=0.1):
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
        self.keep_out_speed = check_positive(keep_out_speed, "MavlinkSwarm keep_out_speed")
        self.catch_up = check_positive(catch_up, "MavlinkSwarm catch_up")
        # (simulated t, system id, last position, reason, telemetry lost): I/O record for the report
        self.lost_log = []
        self._clock_start = {}  # system id -> its vehicle time at the start (I/O bookkeeping)
        self.pacing_timeouts = 0
        self.lags = []  # vehicle clock minus simulated time at every update (s)
        self.paces = []  # simulated seconds per vehicle second at every update
        self._releases = collections.deque([(0.0, 0.0)], maxlen=PACE_UPDATES)  # (simulated t, vehicle t)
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
        return (self.link.world_states(self.system_ids),
                np.array([self.link.age(system_id) for system_id in self.system_ids]))

    def _initialize(self, context, discrete_state):
        self.link.poll()
        states, _ = self._measured()
        missing = [self.system_ids[i] for i in np.flatnonzero(np.isnan(states).any(axis=1))]
        if missing:
            raise RuntimeError(f"MavlinkSwarm: no position and attitude yet from vehicles {missing}")
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(states.reshape(-1))
        self._clock_start = {i: self.link.vehicle_time(i) for i in self.system_ids}
        self._releases = collections.deque([(context.get_time(), 0.0)], maxlen=PACE_UPDATES)
        return EventStatus.Succeeded()

    def _wait_for_vehicles(self, t, status):
        """Block (reading the links) until the update at simulated time ``t`` is due on the
        vehicles' clock: not before the vehicles' clock has advanced ``t`` since the start, and,
        after the diagram fell behind, not faster than ``1 + catch_up`` times that clock (so
        the reference catches up smoothly instead of in a burst). Returns the pace: simulated
        seconds per vehicle second over the last :data:`PACE_UPDATES` updates (about 1; up to
        1 + catch_up)."""
        live = [self.system_ids[i] for i in np.flatnonzero(status > 0.5)]
        if not live:
            return 1.0
        clock = live[0]
        elapsed = lambda: self.link.vehicle_time(clock) - self._clock_start[clock]  # noqa: E731
        t_previous, v_previous = self._releases[-1]
        due = max(t, v_previous + (t - t_previous) / (1.0 + self.catch_up))
        deadline = time.monotonic() + 2.0 * self.loss_timeout
        while elapsed() < due:
            if time.monotonic() > deadline:
                self.pacing_timeouts += 1
                break
            self.link.poll(timeout=0.002)
        vehicle_t = elapsed()
        self.lags.append(vehicle_t - t)
        self._releases.append((t, vehicle_t))
        (t0, v0), (t1, v1) = self._releases[0], self._releases[-1]
        pace = float(np.clip((t1 - t0) / (v1 - v0), 0.0, 1.0 + self.catch_up)) if v1 > v0 else 1.0
        self.paces.append(pace)
        return pace

    def _update(self, context, discrete_state):
        t = context.get_time()
        state = context.get_discrete_state(self._state_index).get_value().reshape(self.num_quads, STATE_SIZE).copy()
        status = context.get_discrete_state(self._status_index).get_value().copy()
        pace = self._wait_for_vehicles(t, status)
        measured, ages = self._measured()
        for i in np.flatnonzero(status > 0.5):
            record = self.link.vehicles[self.system_ids[i]]
            if ages[i] < self.loss_timeout and record.offboard:
                continue
            silent = not ages[i] < self.loss_timeout
            why = (f"no telemetry for {ages[i]:.1f} s" if silent
                   else f"left offboard control (now {record.mode}{': ' + record.last_text() if record.texts else ''})")
            status[i] = 0.0
            self.link.forget_target(self.system_ids[i])
            self.lost_log.append((t, self.system_ids[i], state[i, :3].tolist(), why, silent))
            logger.warning("vehicle %d lost at t = %.2f s, last seen at %s: %s", self.system_ids[i], t,
                           np.round(state[i, :3], 2).tolist(), why)
            if self.on_loss == "land":
                raise VehicleLost(f"vehicle {self.system_ids[i]} lost: {why}")
        live = (status > 0.5) & ~np.isnan(measured).any(axis=1)
        state[live] = measured[live]

        flat = self._flat_port.Eval(context).reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS)
        p, v, a = flat[:, 0, :3], pace * flat[:, 1, :3], pace ** 2 * flat[:, 2, :3]
        lost = status < 0.5
        adjusted = np.zeros(self.num_quads, dtype=bool)
        if lost.any():
            p, v, a, adjusted = keep_out(p, v, a, state[:, :2], state[lost, :2], self.keep_out_radius,
                                         self.keep_out_speed)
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
        lags, paces = np.array(self.lags), np.array(self.paces)
        return {"adjusted_targets": int(context.get_discrete_state(self._adjusted_index).get_value()[0]),
                "lost_vehicles": [{"system_id": i, "t": t, "last_position": p, "reason": why, "telemetry_lost": silent}
                                  for t, i, p, why, silent in self.lost_log],
                "clock_lag_median": float(np.median(lags)) if lags.size else None,
                "clock_lag_max": float(lags.max()) if lags.size else None,
                "pace_mean": float(paces.mean()) if paces.size else None,
                "pace_min": float(paces.min()) if paces.size else None,
                "pacing_timeouts": self.pacing_timeouts}
