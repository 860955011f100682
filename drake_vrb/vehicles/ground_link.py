"""The ground side of the vehicle links: N vehicles told apart by MAVLink system id, whatever
socket their messages arrive on.

:class:`SwarmLink` opens one UDP link per endpoint port (``drake_vrb.mavlink.link``), learns
each vehicle from its messages (its system id, the socket and address it speaks from), keeps the
latest telemetry per vehicle (:class:`VehicleRecord`), sends commands and waits for their
COMMAND_ACK, streams position targets, and keeps link statistics: messages and bytes per
vehicle, sequence-number gaps (lost messages), round-trip times from TIMESYNC, and a log of every
target sent and every position received (world frame).

World frame: ENU with its origin at the geodetic point ``world_reference`` (the scenario's world
origin); each vehicle's local NED origin is placed in it from the vehicle's HOME_POSITION (its
latitude / longitude / altitude and its local coordinates), so vehicles with different EKF
origins share one world frame.

Time: every vehicle reports its own clock (``time_boot_ms``); :meth:`SwarmLink.vehicle_time`
extrapolates it from the last report with the measured clock rate (1 for real vehicles, K for
simulated ones sped up K times), so a ground side can pace itself by the vehicles' clock.

Targets keep flowing when the program is busy elsewhere (building a diagram, writing outputs):
:meth:`SwarmLink.start_keepalive` runs a thread that drains the sockets and, for every vehicle
whose last target is older than two periods of ``rate``, re-sends that target's position as a
hold (velocity and acceleration zero) -- as MAVSDK re-sends its last setpoint -- so the
vehicles' own stream-loss failsafes act only if drake-vrb itself stops. All socket use goes
through one lock.
"""

import collections
import dataclasses
import math
import selectors
import struct
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.math.rotations import body_rates_to_euler_rates
from drake_vrb.mavlink import frames, modes
from drake_vrb.mavlink.link import GROUND_COMPONENT_ID, GROUND_SYSTEM_ID, LOOPBACK, open_udp_link

AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
TARGET_MASK = modes.MASK_POSITION_VELOCITY_ACCELERATION_YAW
MISSION_REPLIES = ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_COUNT", "MISSION_ITEM_INT",
                   "MISSION_ITEM")


@dataclasses.dataclass
class VehicleRecord:
    """The latest of what one vehicle said (wall times from the link's clock)."""

    system_id: int
    link: object
    address: tuple
    autopilot: int = -1
    base_mode: int = 0
    custom_mode: int = 0
    heartbeat_time: float = -math.inf
    position_ned: np.ndarray = None
    velocity_ned: np.ndarray = None
    position_time: float = -math.inf
    quaternion: np.ndarray = None
    body_rates: np.ndarray = None  # FRD, rad/s
    home: tuple = None  # (lat, lon, alt, x, y, z)
    landed_state: int = 0
    sensors_health: int = 0
    texts: list = dataclasses.field(default_factory=list)  # (wall, severity, text)
    acks: list = dataclasses.field(default_factory=list)
    params: dict = dataclasses.field(default_factory=dict)
    param_types: dict = dataclasses.field(default_factory=dict)  # name -> MAV_PARAM_TYPE it reported
    mission: list = dataclasses.field(default_factory=list)  # mission-protocol messages to us, unread
    fence_status: object = None  # its last FENCE_STATUS (ArduPilot)
    last_sequence: int = -1
    received: int = 0
    lost: int = 0
    bytes: int = 0
    round_trips: list = dataclasses.field(default_factory=list)  # s
    targets_sent: int = 0
    clock_samples: collections.deque = dataclasses.field(default_factory=lambda: collections.deque(maxlen=200))
    counts: collections.Counter = dataclasses.field(default_factory=collections.Counter)

    @property
    def armed(self):
        return bool(self.base_mode & modes.MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self):
        return modes.mode_name(self.autopilot, self.custom_mode)

    @property
    def offboard(self):
        return modes.is_offboard(self.autopilot, self.custom_mode)

    def last_text(self, since=-math.inf):
        texts = [text for wall, _, text in self.texts if wall >= since]
        return texts[-1] if texts else ""


class SwarmLink:
    """UDP links to N vehicles (module docstring).

    Args:
        endpoints: ``drake_vrb.mavlink.link.UdpEndpoint``s (``parse_udp_endpoints``).
        signing: None or an object with ``setup(link)`` for every link.
        clock: wall clock (s).
        telemetry_rate: Hz of LOCAL_POSITION_NED and ATTITUDE_QUATERNION asked of each vehicle.
    """

    def __init__(self, endpoints, signing=None, clock=time.monotonic, telemetry_rate=50.0, rate=50.0,
                 heartbeat_period=1.0, timesync_period=1.0):
        self.clock = clock
        self.rate = float(rate)
        self.lock = threading.RLock()
        self._keepalive = None
        self._keepalive_stop = threading.Event()
        self.latest_targets = {}  # system id -> (wall time, position, yaw)
        self.keepalive_targets = 0
        self.telemetry_rate = float(telemetry_rate)
        self.heartbeat_period, self.timesync_period = heartbeat_period, timesync_period
        self.links = []
        self.selector = selectors.DefaultSelector()
        try:
            for endpoint in endpoints:
                for port in endpoint.ports:
                    if endpoint.mode == "udpin":
                        link = open_udp_link((endpoint.host, port), None, system_id=GROUND_SYSTEM_ID,
                                             component_id=GROUND_COMPONENT_ID, signing=signing,
                                             purpose=f"vehicle link {endpoint.mode}:{endpoint.host}:{port}")
                    else:
                        link = open_udp_link((LOOPBACK, 0), (endpoint.host, port), system_id=GROUND_SYSTEM_ID,
                                             component_id=GROUND_COMPONENT_ID, signing=signing,
                                             purpose=f"vehicle link {endpoint.mode}:{endpoint.host}:{port}")
                    self.links.append(link)
                    self.selector.register(link.sock, selectors.EVENT_READ, link)
        except OSError:
            self.close()
            raise
        self.vehicles = {}
        self._world_reference = None
        self._origins = {}  # system id -> world position of its local origin (cached)
        self.start = clock()
        self._last_heartbeat = self._last_timesync = -math.inf
        self.sent_log, self.received_log = [], []

    @property
    def world_reference(self):
        """``(lat, lon, alt)`` of the world origin, or None (no world positions yet)."""
        return self._world_reference

    @world_reference.setter
    def world_reference(self, reference):
        self._world_reference = None if reference is None else tuple(float(v) for v in reference)
        self._origins.clear()

    # -- receiving ----------------------------------------------------------------------------
    def poll(self, timeout=0.0):
        """Read every waiting message (waiting up to ``timeout`` s for the first); send the
        ground station's heartbeat and TIMESYNC requests when due."""
        ready = self.selector.select(timeout=timeout) if timeout > 0 else None
        with self.lock:
            for key, _ in (ready if ready is not None else self.selector.select(timeout=0)):
                link = key.data
                for message, address in link.receive():
                    self._dispatch(link, message, address)
            self._service()

    def _service(self):
        now = self.clock()
        if now - self._last_heartbeat >= self.heartbeat_period:
            self._last_heartbeat = now
            self._broadcast(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                              0, 0, mavlink.MAV_STATE_ACTIVE, 3))
            for link in self.links:
                if link.remote is not None:  # udpout: the vehicle learns us from this
                    link.send(mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID,
                                                                0, 0, mavlink.MAV_STATE_ACTIVE, 3))
        if now - self._last_timesync >= self.timesync_period:
            self._last_timesync = now
            self._broadcast(mavlink.MAVLink_timesync_message(0, int(now * 1e9)))

    def wait_until(self, predicate, timeout):
        """Poll until ``predicate()`` is true (returns True) or ``timeout`` wall s pass (False)."""
        end = self.clock() + timeout
        while True:
            self.poll(timeout=0.0)
            if predicate():
                return True
            remaining = end - self.clock()
            if remaining <= 0:
                return False
            self.poll(timeout=min(remaining, 0.01))

    def _dispatch(self, link, message, address):
        system_id, component = message.get_srcSystem(), message.get_srcComponent()
        if component != AUTOPILOT_COMPONENT:
            return  # cameras, gimbals, other ground stations
        record = self.vehicles.get(system_id)
        if record is None:
            record = self.vehicles[system_id] = VehicleRecord(system_id, link, address)
        record.link, record.address = link, address  # answer where it speaks from now
        sequence = message.get_seq()
        if record.last_sequence >= 0:
            record.lost += (sequence - record.last_sequence - 1) % 256
        record.last_sequence = sequence
        record.received += 1
        record.bytes += len(message.get_msgbuf())
        kind = message.get_type()
        record.counts[kind] += 1
        now = self.clock()
        if kind == "HEARTBEAT":
            if message.type == mavlink.MAV_TYPE_GCS:
                return
            record.autopilot, record.base_mode, record.custom_mode = (message.autopilot, message.base_mode,
                                                                      message.custom_mode)
            if record.heartbeat_time == -math.inf:
                self._configure(record)
            record.heartbeat_time = now
        elif kind == "LOCAL_POSITION_NED":
            record.clock_samples.append((now, message.time_boot_ms * 1e-3))
            record.position_ned = np.array([message.x, message.y, message.z])
            record.velocity_ned = np.array([message.vx, message.vy, message.vz])
            record.position_time = now
            origin = self.origin(system_id)
            if origin is not None:
                position = origin + frames.ned_to_enu(record.position_ned)
                self.received_log.append((now - self.start, system_id, *position,
                                          *frames.ned_to_enu(record.velocity_ned)))
        elif kind == "ATTITUDE_QUATERNION":
            record.quaternion = np.array([message.q1, message.q2, message.q3, message.q4])
            record.body_rates = np.array([message.rollspeed, message.pitchspeed, message.yawspeed])
        elif kind == "HOME_POSITION":
            record.home = (message.latitude * 1e-7, message.longitude * 1e-7, message.altitude * 1e-3,
                           message.x, message.y, message.z)
            self._origins.pop(system_id, None)
        elif kind == "EXTENDED_SYS_STATE":
            record.landed_state = message.landed_state
        elif kind == "SYS_STATUS":
            record.sensors_health = message.onboard_control_sensors_health
        elif kind == "STATUSTEXT":
            record.texts.append((now, message.severity, message.text))
        elif kind == "COMMAND_ACK":
            if message.target_system in (0, GROUND_SYSTEM_ID):
                record.acks.append(message)
        elif kind == "PARAM_VALUE":
            value = message.param_value
            if record.autopilot == modes.AUTOPILOT_PX4 and message.param_type != mavlink.MAV_PARAM_TYPE_REAL32:
                value = struct.unpack("<i", struct.pack("<f", value))[0]  # PX4 sends integers bytewise
            record.params[message.param_id] = value
            record.param_types[message.param_id] = message.param_type
        elif kind in MISSION_REPLIES:
            if message.target_system in (0, GROUND_SYSTEM_ID):
                record.mission.append(message)
        elif kind == "FENCE_STATUS":
            record.fence_status = message
        elif kind == "TIMESYNC" and message.tc1 != 0:
            record.round_trips.append(now - message.ts1 * 1e-9)

    def _configure(self, record):
        """On first contact: the telemetry rates the ground side needs, and the home."""
        for message_id, rate in ((mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, self.telemetry_rate),
                                 (mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, self.telemetry_rate),
                                 (mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0),
                                 (mavlink.MAVLINK_MSG_ID_HOME_POSITION, 1.0)):
            self._send_command(record, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [message_id, 1e6 / rate])
        self._send_command(record, mavlink.MAV_CMD_REQUEST_MESSAGE, [mavlink.MAVLINK_MSG_ID_HOME_POSITION])

    # -- sending ------------------------------------------------------------------------------
    def _broadcast(self, message):
        for record in self.vehicles.values():
            record.link.send(message, record.address)

    def send(self, system_id, message):
        with self.lock:
            record = self.vehicles[system_id]
            record.link.send(message, record.address)

    def _send_command(self, record, command, params, confirmation=0):
        params = list(params) + [0.0] * (7 - len(params))
        record.link.send(mavlink.MAVLink_command_long_message(record.system_id, AUTOPILOT_COMPONENT, command,
                                                              confirmation, *params), record.address)

    def command(self, system_id, command, params, timeout=0.5, attempts=4):
        """Send COMMAND_LONG (re-sent with increasing confirmation, as MAVSDK does) and wait
        for its COMMAND_ACK. Returns ``(result, reason)``: the MAV_RESULT, or None if no ACK
        came, and the last STATUSTEXT the vehicle sent meanwhile."""
        record = self.vehicles[system_id]
        since = self.clock()
        record.acks = [ack for ack in record.acks if ack.command != command]
        for attempt in range(attempts):
            with self.lock:
                self._send_command(record, command, params, confirmation=attempt)
            if self.wait_until(lambda: any(ack.command == command for ack in record.acks), timeout):
                ack = next(ack for ack in record.acks if ack.command == command)
                record.acks.remove(ack)
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    continue
                return ack.result, record.last_text(since)
        return None, record.last_text(since)

    def read_parameters(self, system_id, names, timeout=1.0):
        """``{name: value}`` of the parameters the vehicle answered within ``timeout`` s."""
        record = self.vehicles[system_id]
        for name in names:
            self.send(system_id, mavlink.MAVLink_param_request_read_message(system_id, AUTOPILOT_COMPONENT,
                                                                            name.encode(), -1))
        self.wait_until(lambda: all(name in record.params for name in names), timeout)
        return {name: record.params[name] for name in names if name in record.params}

    def send_target(self, system_id, position, velocity, acceleration, yaw):
        """Stream one position target (world ENU: m, m/s, m/s^2, ENU yaw rad) to a vehicle: a
        SET_POSITION_TARGET_LOCAL_NED in its local NED frame, type_mask 2048."""
        with self.lock:
            position = np.asarray(position, dtype=float)
            record = self.vehicles[system_id]
            p = frames.enu_to_ned(position - self.origin(system_id))
            v = frames.enu_to_ned(velocity)
            a = frames.enu_to_ned(acceleration)
            now = self.clock()
            boot_ms = int((now - self.start) * 1000) & 0xFFFFFFFF
            record.link.send(mavlink.MAVLink_set_position_target_local_ned_message(
                boot_ms, system_id, AUTOPILOT_COMPONENT, modes.FRAME_LOCAL_NED, TARGET_MASK, *p, *v, *a,
                float(frames.yaw_enu_to_ned(yaw)), 0.0), record.address)
            record.targets_sent += 1
            self.latest_targets[system_id] = (now, position, float(yaw))
            self.sent_log.append((now - self.start, system_id, *position, *velocity, *acceleration, yaw))

    def forget_target(self, system_id):
        """Stop re-sending targets to this vehicle (it lands, or it is lost)."""
        with self.lock:
            self.latest_targets.pop(system_id, None)

    def start_keepalive(self):
        """Start the thread that drains the sockets and re-sends stale targets as holds."""
        if self._keepalive is not None:
            return
        self._keepalive_stop.clear()
        self._keepalive = threading.Thread(target=self._keepalive_loop, name="drake-vrb vehicle link", daemon=True)
        self._keepalive.start()

    def stop_keepalive(self):
        if self._keepalive is not None:
            self._keepalive_stop.set()
            self._keepalive.join()
            self._keepalive = None

    def _keepalive_loop(self):
        period = 1.0 / self.rate
        while not self._keepalive_stop.wait(period):
            self.poll()
            with self.lock:
                now = self.clock()
                for system_id, (sent, position, yaw) in list(self.latest_targets.items()):
                    if now - sent > 2.0 * period:
                        self.send_target(system_id, position, np.zeros(3), np.zeros(3), yaw)
                        self.keepalive_targets += 1

    # -- frames ---------------------------------------------------------------------------------
    def origin(self, system_id):
        """World position (ENU, m) of the vehicle's local NED origin, or None until both the
        world reference and the vehicle's HOME_POSITION are known."""
        origin = self._origins.get(system_id)
        if origin is not None:
            return origin
        record = self.vehicles.get(system_id)
        if record is None or record.home is None or self.world_reference is None:
            return None
        lat, lon, alt, x, y, z = record.home
        home_world = frames.ned_to_enu(frames.geodetic_to_ned(lat, lon, alt, self.world_reference))
        origin = self._origins[system_id] = home_world - frames.ned_to_enu(np.array([x, y, z]))
        return origin

    def world_states(self, system_ids):
        """``(N, 12)`` Drake quadrotor states of the vehicles (world ENU, ZYX angles of
        R_ENU_FLU, Euler-angle rates) from their latest telemetry; NaN rows for vehicles whose
        position, attitude or home is not known yet. Vectorized: one call serves the swarm."""
        states = np.full((len(system_ids), 12), np.nan)
        known = [k for k, i in enumerate(system_ids) if i in self.vehicles and self.origin(i) is not None
                 and self.vehicles[i].position_ned is not None and self.vehicles[i].quaternion is not None]
        if known:
            records = [self.vehicles[system_ids[k]] for k in known]
            origins = np.array([self.origin(system_ids[k]) for k in known])
            rpy = frames.enu_rpy_from_ned_quaternion(np.array([r.quaternion for r in records]))
            rates = body_rates_to_euler_rates(rpy, frames.frd_to_flu(np.array([r.body_rates for r in records])))
            states[known, 0:3] = origins + frames.ned_to_enu(np.array([r.position_ned for r in records]))
            states[known, 3:6] = rpy
            states[known, 6:9] = frames.ned_to_enu(np.array([r.velocity_ned for r in records]))
            states[known, 9:12] = rates
        return states

    def world_state(self, system_id):
        """One vehicle's ``(12,)`` state (:meth:`world_states`), or None if incomplete."""
        state = self.world_states([system_id])[0]
        return None if np.isnan(state).any() else state

    def clock_rate(self, system_id):
        """The vehicle's clock rate (its seconds per wall second), measured over the last
        reports (1.0 until 0.5 s of them exist)."""
        samples = self.vehicles[system_id].clock_samples
        if len(samples) < 2 or samples[-1][0] - samples[0][0] < 0.5:
            return 1.0
        (w0, b0), (w1, b1) = samples[0], samples[-1]
        return max((b1 - b0) / (w1 - w0), 1e-3)

    def reported_time(self, system_id):
        """The vehicle's clock (s since its boot) in its last report, not extrapolated."""
        samples = self.vehicles[system_id].clock_samples
        return samples[-1][1] if samples else math.nan

    def vehicle_time(self, system_id):
        """The vehicle's clock now (s since its boot), extrapolated from its last report."""
        samples = self.vehicles[system_id].clock_samples
        if not samples:
            return math.nan
        wall, boot = samples[-1]
        # Extrapolated at most half a second: a silent vehicle's clock stops.
        return boot + min(self.clock() - wall, 0.5) * self.clock_rate(system_id)

    def age(self, system_id):
        """Wall seconds since the vehicle's last position (inf if never)."""
        record = self.vehicles.get(system_id)
        return math.inf if record is None else self.clock() - record.position_time

    def close(self):
        self.stop_keepalive()
        for link in self.links:
            try:
                self.selector.unregister(link.sock)
            except (KeyError, ValueError):
                pass
            link.close()
        self.links = []
