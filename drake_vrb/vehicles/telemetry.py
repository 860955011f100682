"""Telemetry of a simulated vehicle: the MAVLink messages a PX4 / ArduPilot vehicle streams, made
from its airframe state and commander row, and the per-link stream schedule.

A vehicle is seen through a :class:`VehicleView`: views of its rows of the simulation state
(commander, parameters), its airframe state, its clock and where its frames are. Positions go
out in the vehicle's local NED frame whose origin is its home (as PX4's EKF origin), and as
latitude / longitude / altitude from the world origin's geodetic point
(``drake_vrb.mavlink.frames``). What MAVSDK needs before it calls a vehicle healthy: SYS_STATUS
with the gyro, accelerometer, magnetometer and GPS bits present and healthy, a HOME_POSITION, and
positions; the simulated position estimate is valid ``parameters.WARMUP`` s after boot, and
until then the GPS, pre-arm bits and HOME_POSITION are withheld.
"""

import collections
import dataclasses
import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.math.rotations import euler_rates_to_body_rates
from drake_vrb.mavlink import frames
from drake_vrb.mavlink.fence import ALT_MAX, ALT_MIN, CIRCLE, POLYGON
from drake_vrb.vehicles import commander as C


@dataclasses.dataclass
class VehicleView:
    """One vehicle as the protocol handlers see it (``row``, ``params`` are writable views)."""

    index: int
    system_id: int
    row: np.ndarray  # commander row (commander.STATE_SIZE)
    params: np.ndarray  # parameter values (P,)
    settings: np.ndarray  # commander settings from the parameters
    airframe: np.ndarray  # (12,) Drake state, world frame
    t: float  # the vehicle's clock (simulated s since the simulation started)
    origin: np.ndarray  # (3,) world position of the local NED origin (= home)
    world_reference: tuple  # (lat deg, lon deg, alt m) of the world origin
    events: list = dataclasses.field(default_factory=list)  # (severity, text) to send
    stats: collections.Counter = dataclasses.field(default_factory=collections.Counter)  # I/O counts
    fence: object = None  # the geofence.VehicleFence it holds (None: no zones uploaded)
    transfer: object = None  # its mission_transfer.Transfer
    source: tuple = None  # (link, address) of the message being handled

    @property
    def healthy(self):
        return C.is_healthy(self.row, self.t, self.settings)

    def time_boot_ms(self):
        return int((self.t - self.row[C.C_BOOT_TIME]) * 1000.0) & 0xFFFFFFFF

    def local_position(self):
        return frames.enu_to_ned(self.airframe[0:3] - self.origin)

    def local_velocity(self):
        return frames.enu_to_ned(self.airframe[6:9])

    def geodetic(self, world_position=None):
        position = self.airframe[0:3] if world_position is None else world_position
        return frames.ned_to_geodetic(frames.enu_to_ned(position), self.world_reference)

    def attitude_ned(self):
        """(roll, pitch, yaw) of R_NED_FRD and FRD body rates."""
        rpy = self.airframe[3:6]
        body_rates = euler_rates_to_body_rates(rpy[None], self.airframe[None, 9:12])[0]
        return frames.rpy_enu_to_ned(rpy), frames.flu_to_frd(body_rates)


SENSORS = (mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
           | mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_AHRS
           | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
           | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
           | mavlink.MAV_SYS_STATUS_PREARM_CHECK)
NOT_YET_HEALTHY = mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_PREARM_CHECK


def heartbeat(view, autopilot, base_mode, custom_mode):
    status = mavlink.MAV_STATE_ACTIVE if view.row[C.C_ARMED] else mavlink.MAV_STATE_STANDBY
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode, custom_mode,
                                             status, 3)


def sys_status(view):
    """The GEOFENCE bit as ArduPilot's ``AC_Fence::sys_status_*`` sets it: present while a fence
    is checked (zones uploaded or a limit set), enabled unless it only reports, healthy unless
    breached -- MAVProxy's fence module reports a breach whenever the health bit is clear."""
    s, geofence = view.settings, mavlink.MAV_SYS_STATUS_GEOFENCE
    limits = np.isfinite(s[[C.S_FENCE_ALT_MAX, C.S_FENCE_ALT_MIN, C.S_FENCE_RADIUS]]).any()
    present = geofence if s[C.S_FENCE_ACTION] and (limits or view.fence is not None) else 0
    enabled = present if s[C.S_FENCE_ACTION] > 1 else 0  # FenceAction: not NONE or WARN
    healthy = 0 if view.row[C.C_FENCE_BREACHES] else geofence
    health = (SENSORS if view.healthy else SENSORS & ~NOT_YET_HEALTHY) | healthy
    return mavlink.MAVLink_sys_status_message(SENSORS | present, SENSORS | enabled, health, 250, 16200, 1000, 95, 0,
                                              0, 0, 0, 0, 0)


def extended_sys_state(view):
    return mavlink.MAVLink_extended_sys_state_message(mavlink.MAV_VTOL_STATE_UNDEFINED, int(view.row[C.C_LANDED]))


def attitude(view):
    rpy, rates = view.attitude_ned()
    return mavlink.MAVLink_attitude_message(view.time_boot_ms(), *rpy, *rates)


def attitude_quaternion(view):
    rpy, rates = view.attitude_ned()
    q = frames.ned_quaternion_from_enu_rpy(view.airframe[3:6])[0]
    return mavlink.MAVLink_attitude_quaternion_message(view.time_boot_ms(), *q, *rates, [0.0] * 4)


def local_position_ned(view):
    return mavlink.MAVLink_local_position_ned_message(view.time_boot_ms(), *view.local_position(),
                                                      *view.local_velocity())


def global_position_int(view):
    lat, lon, alt = view.geodetic()
    v = view.local_velocity()
    heading = int(round(math.degrees(frames.yaw_enu_to_ned(view.airframe[5])) % 360.0 * 100)) % 36000
    relative = view.airframe[2] - view.origin[2]
    return mavlink.MAVLink_global_position_int_message(
        view.time_boot_ms(), int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
        int(round(float(alt) * 1000)), int(round(relative * 1000)), *(int(round(c * 100)) for c in v), heading)


def gps_raw_int(view):
    lat, lon, alt = view.geodetic()
    v = view.local_velocity()
    speed = math.hypot(v[0], v[1])
    course = int(math.degrees(math.atan2(v[1], v[0])) % 360 * 100) if speed > 0.1 else 65535
    fix = mavlink.GPS_FIX_TYPE_3D_FIX if view.healthy else mavlink.GPS_FIX_TYPE_NO_FIX
    return mavlink.MAVLink_gps_raw_int_message(int(view.t * 1e6), fix, int(round(float(lat) * 1e7)),
                                               int(round(float(lon) * 1e7)), int(round(float(alt) * 1000)),
                                               70, 100, int(speed * 100), course, 12)


def vfr_hud(view):
    v = view.local_velocity()
    speed = math.hypot(v[0], v[1])
    heading = int(math.degrees(frames.yaw_enu_to_ned(view.airframe[5])) % 360)
    return mavlink.MAVLink_vfr_hud_message(speed, speed, heading, 50 if view.row[C.C_ARMED] else 0,
                                           float(view.geodetic()[2]), -float(v[2]))


def battery_status(view):
    return mavlink.MAVLink_battery_status_message(0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO,
                                                  2500, [4050] * 4 + [65535] * 6, 1000, 100, -1, 95)


def home_position(view):
    """None until the position estimate is valid (PX4 sets home then)."""
    if not view.healthy:
        return None
    lat, lon, alt = view.geodetic(view.origin)
    return mavlink.MAVLink_home_position_message(int(round(float(lat) * 1e7)), int(round(float(lon) * 1e7)),
                                                 int(round(float(alt) * 1000)), 0.0, 0.0, 0.0,
                                                 [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0)


def position_target_local_ned(view):
    """The active target (what the vehicle tracks), in its local NED frame; None if none."""
    target = view.row[C.C_ACTIVE]
    if np.all(np.isnan(target[0:9])):
        return None
    p = frames.enu_to_ned(target[0:3] - view.origin)
    v, a = frames.enu_to_ned(target[3:6]), frames.enu_to_ned(target[6:9])
    yaw = frames.yaw_enu_to_ned(target[9]) if np.isfinite(target[9]) else math.nan
    return mavlink.MAVLink_position_target_local_ned_message(
        view.time_boot_ms(), mavlink.MAV_FRAME_LOCAL_NED, 0, *p, *v, *a, yaw, -target[10])


def fence_status(view):
    """ArduPilot's FENCE_STATUS (``GCS_MAVLINK::send_fence_status``) while its fence is enabled:
    breached or not, the breaches counted, the type of the present breach (boundary over max
    altitude over min altitude), when it began (ms since boot); no avoidance, so mitigation NONE."""
    if not view.settings[C.S_FENCE_STATUS]:
        return None
    bits = int(view.row[C.C_FENCE_BREACHES])
    kind = (mavlink.FENCE_BREACH_BOUNDARY if bits & (CIRCLE | POLYGON) else mavlink.FENCE_BREACH_MAXALT
            if bits & ALT_MAX else mavlink.FENCE_BREACH_MINALT if bits & ALT_MIN else mavlink.FENCE_BREACH_NONE)
    began = view.row[C.C_FENCE_TIME]
    time_ms = 0 if np.isnan(began) else int((began - view.row[C.C_BOOT_TIME]) * 1000.0) & 0xFFFFFFFF
    return mavlink.MAVLink_fence_status_message(int(bits != 0), int(view.row[C.C_FENCE_COUNT]) & 0xFFFF, kind,
                                                time_ms, mavlink.FENCE_MITIGATE_NONE)


MAKERS = {
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: attitude,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    mavlink.MAVLINK_MSG_ID_FENCE_STATUS: fence_status,
}

# Default stream rates (Hz, wall clock) of a vehicle link; SET_MESSAGE_INTERVAL changes them
# per link (0 = back to the default, -1 = off). PX4's "onboard" link streams more; these are
# what MAVSDK and MAVProxy need, trimmed.
DEFAULT_RATES = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
    mavlink.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    mavlink.MAVLINK_MSG_ID_HOME_POSITION: 0.2,
    mavlink.MAVLINK_MSG_ID_FENCE_STATUS: 1.0,  # ArduPilot's extended status stream; PX4 sends none
}
MAX_RATE = 250.0  # Hz: faster requests are served at this rate


class Streams:
    """The stream schedule of one link (wall-clock I/O bookkeeping, not simulation state)."""

    def __init__(self):
        self.rates = dict(DEFAULT_RATES)
        self.next_due = {}

    def set_interval(self, message_id, interval_us):
        """MAV_CMD_SET_MESSAGE_INTERVAL: microseconds, 0 = default, -1 = off. Returns the rate
        set (Hz), or None for a message this vehicle cannot stream."""
        if message_id not in MAKERS and message_id != mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return None
        if interval_us < 0:
            rate = 0.0
        elif interval_us == 0:
            rate = DEFAULT_RATES.get(message_id, 0.0)
        else:
            rate = min(1e6 / interval_us, MAX_RATE)
        self.rates[message_id] = rate
        self.next_due.pop(message_id, None)
        return rate

    def due(self, now):
        """Message ids due at wall time ``now``; schedules their next transmission."""
        out = []
        for message_id, rate in self.rates.items():
            if rate <= 0.0:
                continue
            due = self.next_due.get(message_id, now)
            if now >= due:
                out.append(message_id)
                # Keep the cadence, but never try to catch up after a stall.
                following = due + 1.0 / rate
                self.next_due[message_id] = following if following > now else now + 1.0 / rate
        return out
