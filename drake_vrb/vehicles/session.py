"""A flight session on MAVLink vehicles as a checked sequence of steps, each with a timeout and a
message that names the vehicle that failed it:

1. ``discover``: heartbeats from N autopilots (PX4 or ArduPilot);
2. ``preflight``: each has a valid position and home, is landed and disarmed, stands inside the
   scenario's area and flight volume (its fences and ceiling, and so does its takeoff), clear of
   the obstacles and of the other vehicles;
   ``fence`` (with a ``fence_action``): the flight volume uploaded as every vehicle's own fence
   and verified (``drake_vrb.vehicles.fence_upload``);
3. ``assign``: vehicles to the initial formation's slots, minimum total squared distance;
4. ``arm`` (ArduPilot: in GUIDED), ``takeoff`` (MAV_CMD_NAV_TAKEOFF), ``offboard`` (targets
   streamed, then PX4 OFFBOARD / ArduPilot GUIDED);
5. ``to_slots``: a checked collision-free transit (``drake_vrb.vehicles.transit``) from where the
   vehicles hover to their slots, inside the flight volume;
6. (the caller hands over to the VRB: the swarm diagram with ``MavlinkSwarm``);
7. ``return`` and ``land``: a checked transit back above the spawn points, MAV_CMD_NAV_LAND,
   landed and disarmed. Lost vehicles are blocked regions for the return; if no return plan
   exists the vehicles land where they are.

Durations of flight (takeoff, transit, landing) are on the vehicles' clock, which the session
reads from their telemetry (``SwarmLink.vehicle_time``): real vehicles run at the wall clock,
``drake-vrb vehicles --speedup K`` at K times it, and the session follows either. The link's
keepalive thread keeps every vehicle that has a target receiving it throughout.
"""

import dataclasses
import logging
import math
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink import modes
from drake_vrb.vehicles.fence_upload import FenceUploadError, install_fences
from drake_vrb.vehicles.transit import TransitError, assign_slots, plan_transit, volume_problem

logger = logging.getLogger("drake_vrb.vehicles")

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
# The parameters of the autopilots' own stream-loss failsafes (read and reported at preflight).
LOSS_PARAMETERS = {modes.AUTOPILOT_PX4: ("COM_OF_LOSS_T", "COM_OBL_RC_ACT"),
                   modes.AUTOPILOT_ARDUPILOTMEGA: ("GUID_TIMEOUT",)}
RESULT_NAMES = {key: value.name for key, value in mavlink.enums["MAV_RESULT"].items()}


class SessionError(RuntimeError):
    """A session step failed; ``step`` names it, ``system_id`` the vehicle (or None)."""

    def __init__(self, step, message, system_id=None):
        who = f"vehicle {system_id}: " if system_id is not None else ""
        super().__init__(f"{step}: {who}{message}")
        self.step, self.system_id = step, system_id


@dataclasses.dataclass
class SessionSettings:
    """Limits and timeouts of a session (m, m/s, s; "vehicle s" are on the vehicles' clock)."""

    discover_timeout: float = 10.0  # wall s
    preflight_timeout: float = 10.0  # wall s
    command_timeout: float = 3.0  # wall s for an ACK and the state it announces (heartbeats are 1 Hz)
    takeoff_altitude: float = 2.5  # m above home (PX4 raises lower values to MIS_TAKEOFF_ALT)
    prestream: float = 1.5  # vehicle s of targets before OFFBOARD (PX4 wants > 1 s above 2 Hz)
    layer_base: float = 2.5  # m: lowest transit layer
    layer_spacing: float = 0.75  # m between transit layers
    max_speed: float = 2.0  # m/s horizontal in transit
    max_climb: float = 1.0  # m/s vertical in transit
    max_acceleration: float = 2.0  # m/s^2 in transit
    margin: float = 0.3  # m of extra clearance to obstacles in transit
    arrival_tolerance: float = 0.3  # m from a slot (or spawn column) to count as arrived
    arrival_timeout: float = 15.0  # vehicle s after the planned transit ends
    area_margin: float = 20.0  # m around the scenario's formation and obstacles
    loss_timeout: float = 1.0  # wall s without telemetry before a vehicle is lost
    fence_timeout: float = 5.0  # wall s for the fences' upload, download and parameters


class Session:
    """One session (module docstring) over a ``SwarmLink``.

    Args:
        link: the ``ground_link.SwarmLink``.
        count: N vehicles to fly.
        slots: ``(N, 3)`` world positions of the initial formation's slots; ``slot_yaw`` the
            formation's heading (ENU rad).
        obstacles: ``(K, 3)`` cylinders ``[x, y, r]``; ``separation``: required distance between
            vehicles; ``quad_radius``: m.
        world_reference: ``(lat, lon, alt)`` of the world origin, or None for the home of the
            lowest system id.
        volume: the scenario's FlightVolume (None: none); ``fence_action``: with one (a key of
            ``mavlink.fence.ACTIONS``), the ``fence`` step uploads it as the vehicles' fence.
    """

    def __init__(self, link, count, slots, slot_yaw, obstacles, separation, quad_radius, settings=None,
                 world_reference=None, volume=None, fence_action=None):
        self.link, self.count = link, int(count)
        self.slots = np.asarray(slots, dtype=float).reshape(self.count, 3)
        self.slot_yaw = float(slot_yaw)
        self.obstacles = np.asarray(obstacles, dtype=float).reshape(-1, 3)
        self.separation, self.quad_radius = float(separation), float(quad_radius)
        self.settings = SessionSettings() if settings is None else settings
        self.world_reference = world_reference
        self.system_ids = []  # the vehicles flown, by slot: system_ids[j] flies slot j
        self.spawn = {}  # system id -> world position at preflight
        self.lost = {}  # system id -> last known world position
        self.steps = []  # (name, ok, wall s, message)
        self.plans = {}
        self.failsafe_parameters = {}  # system id -> {name: value}
        self.volume, self.fence_action = volume, fence_action
        self.fence_report = None

    # -- bookkeeping ----------------------------------------------------------------------------
    def run_step(self, name, function, *args):
        start = time.monotonic()
        try:
            result = function(*args)
        except SessionError as error:
            self.steps.append({"step": name, "ok": False, "wall_time": time.monotonic() - start, "message": str(error)})
            logger.error("%s", error)
            raise
        except KeyboardInterrupt:
            self.steps.append({"step": name, "ok": False, "wall_time": time.monotonic() - start,
                               "message": "interrupted (Ctrl-C)"})
            raise
        self.steps.append({"step": name, "ok": True, "wall_time": time.monotonic() - start, "message": ""})
        logger.info("session step %s done in %.1f s", name, time.monotonic() - start)
        return result

    def record(self, system_id):
        return self.link.vehicles[system_id]

    def clock_vehicle(self):
        return next((i for i in self.system_ids if i not in self.lost), self.system_ids[0])

    def wall(self, vehicle_seconds):
        """Wall seconds that ``vehicle_seconds`` of the vehicles' clock take now."""
        return vehicle_seconds / self.link.clock_rate(self.clock_vehicle())

    def vehicle_time(self):
        return self.link.vehicle_time(self.clock_vehicle())

    def positions(self, system_ids=None):
        ids = self.system_ids if system_ids is None else system_ids
        return np.array([self.link.world_state(i)[:3] for i in ids])

    def _wait_each(self, step, ids, predicate, timeout, what):
        """Wait until ``predicate(id)`` holds for every vehicle; SessionError naming the first
        that does not, with its last STATUSTEXT."""
        self.link.wait_until(lambda: all(predicate(i) for i in ids), timeout)
        for i in ids:
            if not predicate(i):
                text = self.record(i).last_text() if i in self.link.vehicles else ""
                said = f" (it said: {text!r})" if text else ""
                raise SessionError(step, f"{what} within {timeout:.1f} s{said}", i)

    def mark_lost(self, system_id, last_position):
        """A vehicle lost while the VRB flew (``MavlinkSwarm``): no more commands, and its last
        position is a blocked region for the others' return."""
        self.lost[system_id] = None if last_position is None else np.asarray(last_position, dtype=float)
        self.link.forget_target(system_id)

    def _check_alive(self, step):
        self.link.poll()  # what waited in the sockets first: this thread may have been kept from reading
        for i in self.system_ids:
            if i not in self.lost and self.link.age(i) > self.settings.loss_timeout:
                state = self.link.world_state(i)
                self.mark_lost(i, None if state is None else state[:3])
                raise SessionError(step, f"telemetry lost for {self.link.age(i):.1f} s", i)

    # -- steps ------------------------------------------------------------------------------------
    def discover(self):
        s = self.settings

        def autopilots():
            return sorted(i for i, r in self.link.vehicles.items() if r.autopilot >= 0)

        self.link.wait_until(lambda: len(autopilots()) >= self.count, s.discover_timeout)
        found = autopilots()
        if len(found) < self.count:
            raise SessionError("discover", f"heard {len(found)} of {self.count} vehicles within "
                               f"{s.discover_timeout:.0f} s (system ids {found}); check the endpoints and ports")
        if len(found) > self.count:
            logger.warning("discover: %d vehicles answer (%s); flying the %d lowest system ids", len(found), found,
                           self.count)
        chosen = found[:self.count]
        for i in chosen:
            if self.record(i).autopilot not in (modes.AUTOPILOT_PX4, modes.AUTOPILOT_ARDUPILOTMEGA):
                raise SessionError("discover", f"autopilot type {self.record(i).autopilot} is neither PX4 (12) "
                                   f"nor ArduPilot (3)", i)
        self.system_ids = chosen
        self.link.start_keepalive()
        return chosen

    def preflight(self):
        s = self.settings
        ids = self.system_ids
        self._wait_each("preflight", ids, lambda i: self.record(i).home is not None, s.preflight_timeout,
                        "no HOME_POSITION (position estimate not valid?)")
        if self.world_reference is None:
            self.world_reference = self.record(min(ids)).home[:3]
        self.link.world_reference = tuple(self.world_reference)
        self._wait_each("preflight", ids, lambda i: self.link.world_state(i) is not None, s.preflight_timeout,
                        "no LOCAL_POSITION_NED and ATTITUDE_QUATERNION")
        self._wait_each("preflight", ids, lambda i: self.record(i).landed_state == ON_GROUND, s.preflight_timeout,
                        "not landed (EXTENDED_SYS_STATE)")
        for i in ids:
            if self.record(i).armed:
                raise SessionError("preflight", "is already armed; disarm it first", i)
        lo = np.vstack([self.slots[:, :2], self.obstacles[:, :2]]).min(axis=0) - s.area_margin
        hi = np.vstack([self.slots[:, :2], self.obstacles[:, :2]]).max(axis=0) + s.area_margin
        positions = self.positions(ids)
        for i, p in zip(ids, positions):
            if np.any(p[:2] < lo) or np.any(p[:2] > hi):
                raise SessionError("preflight", f"stands at {np.round(p, 2).tolist()}, outside the scenario's area "
                                   f"x {lo[0]:.1f}..{hi[0]:.1f}, y {lo[1]:.1f}..{hi[1]:.1f} m", i)
            if len(self.obstacles):
                surface = np.hypot(*(p[:2] - self.obstacles[:, :2]).T) - self.obstacles[:, 2]
                k = int(np.argmin(surface - self.quad_radius))
                needed = self.quad_radius + s.margin
                if surface[k] < needed:
                    where = "inside" if surface[k] < 0 else f"{surface[k]:.2f} m from the surface of"
                    raise SessionError("preflight", f"stands {where} obstacle {k} (its centre needs {needed:.2f} m)", i)
            if self.volume is not None:
                margin = self.quad_radius + s.margin
                problem = volume_problem(self.volume, p, margin, vertical=False)
                if problem:
                    raise SessionError("preflight", f"stands outside the flight volume: {problem}", i)
                problem = volume_problem(self.volume, p + [0.0, 0.0, s.takeoff_altitude], margin, vertical=True)
                if problem:
                    raise SessionError("preflight", f"would take off out of the flight volume: {problem}", i)
        for a in range(len(ids)):
            for b in range(a + 1, len(ids)):
                d = np.linalg.norm(positions[a, :2] - positions[b, :2])
                if d < self.separation:
                    raise SessionError("preflight", f"stands {d:.2f} m from vehicle {ids[b]} (at least "
                                       f"{self.separation:.2f} m needed)", ids[a])
        self.spawn = {i: p.copy() for i, p in zip(ids, positions)}
        for i in ids:  # the stream-loss failsafe each vehicle will apply if drake-vrb stops
            names = LOSS_PARAMETERS[self.record(i).autopilot]
            self.failsafe_parameters[i] = self.link.read_parameters(i, names)
            missing = [name for name in names if name not in self.failsafe_parameters[i]]
            if missing:
                logger.warning("preflight: vehicle %d did not report %s: its stream-loss failsafe is unknown", i,
                               missing)

    def fence(self):
        """Upload the flight volume as every vehicle's own fence, with ``fence_action``, and verify
        it (``fence_upload.install_fences``)."""
        homes = {i: float(self.spawn[i][2]) for i in self.system_ids}
        try:
            self.fence_report = install_fences(self.link, self.system_ids, self.volume, self.world_reference, homes,
                                               self.fence_action, self.settings.fence_timeout)
        except FenceUploadError as error:
            raise SessionError("fence", str(error), error.system_id) from None

    def assign(self):
        ids = self.system_ids
        slot_of = assign_slots(np.array([self.spawn[i] for i in ids]), self.slots)
        by_slot = [0] * self.count
        for i, slot in zip(ids, slot_of):
            by_slot[slot] = i
        self.system_ids = by_slot
        return by_slot

    def command_each(self, step, command, params_of, what, ids=None, attempts=1):
        """Send a command to each vehicle; SessionError naming the first that refuses it
        ``attempts`` times (re-asked after a second of the vehicles' clock)."""
        for i in self.system_ids if ids is None else ids:
            for attempt in range(attempts):
                result, text = self.link.command(i, command, params_of(i), timeout=0.5)
                if result == ACCEPTED:
                    break
                if attempt + 1 < attempts:
                    self._wait_vehicle_seconds(step, 1.0)
            if result != ACCEPTED:
                reason = "no COMMAND_ACK" if result is None else RESULT_NAMES.get(result, str(result))
                raise SessionError(step, f"{what} refused: {reason}" + (f" ({text})" if text else ""), i)

    def arm(self):
        s = self.settings
        ardupilot = [i for i in self.system_ids if self.record(i).autopilot == modes.AUTOPILOT_ARDUPILOTMEGA]
        for i in ardupilot:  # ArduCopter takes off only in GUIDED
            result, text = self.link.command(i, mavlink.MAV_CMD_DO_SET_MODE, modes.offboard_mode_command(
                modes.AUTOPILOT_ARDUPILOTMEGA))
            if result != ACCEPTED:
                raise SessionError("arm", f"GUIDED refused: {RESULT_NAMES.get(result, 'no COMMAND_ACK')} {text}", i)
        self.command_each("arm", mavlink.MAV_CMD_COMPONENT_ARM_DISARM, lambda i: [1.0], "arming")
        self._wait_each("arm", self.system_ids, lambda i: self.record(i).armed, s.command_timeout,
                        "not armed in its heartbeat")

    def takeoff(self):
        s = self.settings

        def altitude_param(i):
            record = self.record(i)
            if record.autopilot == modes.AUTOPILOT_PX4:
                return [0.0, 0.0, 0.0, math.nan, math.nan, math.nan, record.home[2] + s.takeoff_altitude]
            return [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, s.takeoff_altitude]

        self.command_each("takeoff", mavlink.MAV_CMD_NAV_TAKEOFF, altitude_param, "takeoff")

        def settled(i):  # at (or above: PX4 raises it to MIS_TAKEOFF_ALT) the takeoff height, climb over
            state = self.link.world_state(i)
            return state[2] - self.spawn[i][2] > s.takeoff_altitude - 0.25 and abs(state[8]) < 0.2

        self._wait_each("takeoff", self.system_ids, settled, self.wall(s.takeoff_altitude / 0.5 + 10.0),
                        f"not settled {s.takeoff_altitude:.1f} m up")

    def _wait_vehicle_seconds(self, step, seconds):
        """Wait until the vehicles' own reports say ``seconds`` of their clock passed."""
        clock = self.clock_vehicle()
        end = self.link.reported_time(clock) + seconds
        while not self.link.reported_time(clock) >= end:
            self._check_alive(step)
            self.link.poll(timeout=0.01)

    def offboard(self, ids=None):
        """Stream a hold at each vehicle's position, then switch to OFFBOARD / GUIDED (a
        refusal -- e.g. PX4 has not seen 1 s of stream yet -- is retried twice)."""
        s = self.settings
        ids = self.system_ids if ids is None else ids
        for i in ids:  # the keepalive repeats these
            self.link.send_target(i, self.link.world_state(i)[:3], np.zeros(3), np.zeros(3), self.slot_yaw)
        self._wait_vehicle_seconds("offboard", s.prestream)
        self.command_each("offboard", mavlink.MAV_CMD_DO_SET_MODE,
                          lambda i: list(modes.offboard_mode_command(self.record(i).autopilot)), "offboard mode",
                          ids=ids, attempts=3)
        self._wait_each("offboard", ids, lambda i: self.record(i).offboard, s.command_timeout,
                        "not in OFFBOARD / GUIDED in its heartbeat")

    def fly(self, step, plan, ids, goals):
        """Stream ``plan`` to vehicles ``ids`` (in plan order) in real time, then wait until each
        is within the arrival tolerance of its goal."""
        s = self.settings
        start = self.vehicle_time()
        yaw = self.slot_yaw
        while True:
            self._check_alive(step)
            t = self.vehicle_time() - start
            p, v, a = plan.sample(min(t, plan.duration))
            for k, i in enumerate(ids):
                self.link.send_target(i, p[k], v[k], a[k], yaw)
            if t >= plan.duration:
                break
            self.link.poll(timeout=1.0 / self.link.rate)
        goals = dict(zip(ids, goals))
        self._wait_each(step, ids, lambda i: np.linalg.norm(self.link.world_state(i)[:3] - goals[i])
                        < s.arrival_tolerance, self.wall(s.arrival_timeout), "not at its goal")

    def plan(self, step, ids, starts, goals, blocked=()):
        s = self.settings
        obstacles = self.obstacles
        if len(blocked):
            keep_out = np.c_[np.asarray(blocked)[:, :2], np.full(len(blocked), 2 * self.quad_radius)]
            obstacles = np.vstack([obstacles, keep_out])
        try:
            plan = plan_transit(starts, goals, obstacles, separation=self.separation,
                                clearance=self.quad_radius + s.margin, layer_base=s.layer_base,
                                layer_spacing=s.layer_spacing, max_speed=s.max_speed, max_climb=s.max_climb,
                                max_acceleration=s.max_acceleration)
        except TransitError as error:
            raise SessionError(step, f"no collision-free transit: {error}") from None
        problem = None if self.volume is None else plan.volume_problem(self.volume, self.quad_radius + s.margin)
        if problem:
            raise SessionError(step, f"the transit would leave the flight volume: {problem[1]}", ids[problem[0]])
        self.plans[step] = plan
        return plan

    def to_slots(self):
        plan = self.plan("to_slots", self.system_ids, self.positions(), self.slots)
        self.fly("to_slots", plan, self.system_ids, self.slots)

    def flying(self):
        """Vehicles (not lost) that are armed."""
        return [i for i in self.system_ids if i not in self.lost and self.record(i).armed]

    def return_home(self):
        """Fly the vehicles back above their spawn points (a checked transit around obstacles and
        lost vehicles); if no plan exists, they land where they are."""
        ids = [i for i in self.flying() if self.link.world_state(i)[2] - self.spawn[i][2] > 0.3]
        if not ids:
            return
        if not all(self.record(i).offboard for i in ids):  # e.g. a session that stopped before offboard
            self.offboard([i for i in ids if not self.record(i).offboard])
        blocked = [p for p in self.lost.values() if p is not None]
        goals = np.array([[*self.spawn[i][:2], self.spawn[i][2] + self.settings.layer_base] for i in ids])
        plan = self.plan("return", ids, self.positions(ids), goals, blocked)
        self.fly("return", plan, ids, goals)

    def land(self):
        s = self.settings
        ids = self.flying()
        for i in ids:
            self.link.forget_target(i)
        problems = []
        for i in ids:
            result, text = self.link.command(i, mavlink.MAV_CMD_NAV_LAND, [0.0, 0.0, 0.0, math.nan])
            if result != ACCEPTED:
                problems.append(f"vehicle {i}: land refused ({RESULT_NAMES.get(result, 'no COMMAND_ACK')} {text})")
        height = max((self.link.world_state(i)[2] - self.spawn[i][2] for i in ids), default=0.0)
        self.link.wait_until(lambda: all(self.record(i).landed_state == ON_GROUND and not self.record(i).armed
                                         for i in ids), self.wall(height / 0.5 + 10.0) + s.command_timeout)
        for i in ids:
            record = self.record(i)
            if record.landed_state == ON_GROUND and record.armed:
                self.link.command(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0])
            elif record.landed_state != ON_GROUND:
                problems.append(f"vehicle {i}: not landed (landed state {record.landed_state})")
        if problems:
            raise SessionError("land", "; ".join(problems))

    def disarm_grounded(self):
        """Disarm vehicles that were armed but never took off (a session that stopped early)."""
        for i in self.flying():
            if self.record(i).landed_state == ON_GROUND:
                self.link.forget_target(i)
                self.link.command(i, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0])

    def report(self):
        return {"steps": self.steps, "system_ids_by_slot": self.system_ids,
                "world_reference": None if self.world_reference is None else list(self.world_reference),
                "spawn": {str(i): p.tolist() for i, p in self.spawn.items()},
                "lost": {str(i): (None if p is None else np.asarray(p).tolist()) for i, p in self.lost.items()},
                "transit_durations": {k: plan.duration for k, plan in self.plans.items()},
                "failsafe_parameters": {str(i): p for i, p in self.failsafe_parameters.items()},
                "fence": self.fence_report}
