"""The simulated autopilots' parameters: which ones exist, their MAVLink types and defaults, how
PARAM_VALUE carries them, and the commander settings they set.

PX4 sends integer parameters BYTEWISE (the int32 bits in PARAM_VALUE's float field,
MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE); ArduPilot sends their value cast to float
(PARAM_ENCODE_C_CAST). A client that sets a parameter with the wrong type gets no echo (MAVSDK
reports a type error), as from the autopilots.

Simulated (they change what the vehicle does): PX4 MIS_TAKEOFF_ALT, MPC_XY_VEL_MAX,
MPC_XY_CRUISE, MPC_Z_VEL_MAX_UP / _DN, MPC_TKO_SPEED, MPC_LAND_SPEED, RTL_RETURN_ALT,
COM_OF_LOSS_T, COM_OBL_RC_ACT (3 Return, 4 Land, anything else holds), COM_DISARM_LAND,
COM_DISARM_PRFLT; ArduPilot WPNAV_SPEED, WPNAV_SPEED_UP / _DN, LAND_SPEED, RTL_ALT,
DISARM_DELAY, GUID_TIMEOUT; the geofence's (``drake_vrb.vehicles.geofence``): PX4 GF_ACTION,
GF_MAX_HOR_DIST, GF_MAX_VER_DIST (``navigator/geofence_params.yaml``), ArduPilot FENCE_ENABLE,
FENCE_TYPE, FENCE_ACTION, FENCE_ALT_MAX, FENCE_ALT_MIN, FENCE_RADIUS, FENCE_MARGIN
(``AC_Fence.cpp``, Copter's defaults). The others are stored and echoed for ground stations only.
"""

import dataclasses
import struct

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.fence import ALT_MAX, ALT_MIN, CIRCLE, POLYGON
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.geofence import FenceAction

INT8, INT32, REAL32 = mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
_INTEGER_TYPES = {mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_INT8, mavlink.MAV_PARAM_TYPE_UINT16,
                  mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_UINT32, mavlink.MAV_PARAM_TYPE_INT32}

SYSTEM_ID = "system id"  # placeholder default: the vehicle's own MAVLink system id

PX4 = (  # name, type, default (PX4 v1.14 defaults)
    ("MIS_TAKEOFF_ALT", REAL32, 2.5), ("MPC_XY_VEL_MAX", REAL32, 12.0), ("MPC_XY_CRUISE", REAL32, 5.0),
    ("MPC_Z_VEL_MAX_UP", REAL32, 3.0), ("MPC_Z_VEL_MAX_DN", REAL32, 1.5), ("MPC_TKO_SPEED", REAL32, 1.5),
    ("MPC_LAND_SPEED", REAL32, 0.7), ("RTL_RETURN_ALT", REAL32, 30.0), ("COM_OF_LOSS_T", REAL32, 1.0),
    ("COM_OBL_RC_ACT", INT32, 0), ("COM_DISARM_LAND", REAL32, 2.0), ("COM_DISARM_PRFLT", REAL32, 10.0),
    ("COM_RCL_EXCEPT", INT32, 4), ("NAV_RCL_ACT", INT32, 0), ("NAV_DLL_ACT", INT32, 0),
    ("CAL_GYRO0_ID", INT32, 1310988), ("CAL_ACC0_ID", INT32, 1310988), ("CAL_MAG0_ID", INT32, 197388),
    ("SYS_HITL", INT32, 0), ("SYS_AUTOSTART", INT32, 4001), ("MAV_SYS_ID", INT32, SYSTEM_ID),
    ("MAV_COMP_ID", INT32, 1), ("GF_ACTION", INT32, 2), ("GF_MAX_HOR_DIST", REAL32, 0.0),
    ("GF_MAX_VER_DIST", REAL32, 0.0),
)

ARDUPILOT = (  # ArduCopter 4.5 names and units (cm, cm/s where ArduPilot uses them)
    ("SYSID_THISMAV", INT32, SYSTEM_ID), ("WPNAV_SPEED", REAL32, 500.0), ("WPNAV_SPEED_UP", REAL32, 250.0),
    ("WPNAV_SPEED_DN", REAL32, 150.0), ("LAND_SPEED", REAL32, 50.0), ("RTL_ALT", REAL32, 1500.0),
    ("DISARM_DELAY", INT32, 10), ("GUID_TIMEOUT", REAL32, 3.0), ("FS_GCS_ENABLE", INT32, 0),
    ("PILOT_TKOFF_ALT", REAL32, 0.0), ("FRAME_CLASS", INT32, 1),
    ("INS_GYROFFS_X", REAL32, 0.001), ("INS_GYROFFS_Y", REAL32, 0.001), ("INS_GYROFFS_Z", REAL32, 0.001),
    ("INS_ACCOFFS_X", REAL32, 0.001), ("INS_ACCOFFS_Y", REAL32, 0.001), ("INS_ACCOFFS_Z", REAL32, 0.001),
    ("COMPASS_OFS_X", REAL32, 5.0), ("COMPASS_OFS_Y", REAL32, 5.0), ("COMPASS_OFS_Z", REAL32, 5.0),
    ("FENCE_ENABLE", INT8, 0), ("FENCE_TYPE", INT8, 7), ("FENCE_ACTION", INT8, 1), ("FENCE_ALT_MAX", REAL32, 100.0),
    ("FENCE_ALT_MIN", REAL32, -10.0), ("FENCE_RADIUS", REAL32, 300.0), ("FENCE_MARGIN", REAL32, 2.0),
)

WARMUP = 1.0  # s after boot before the simulated position estimate (and home) is valid


@dataclasses.dataclass(frozen=True)
class ParameterTable:
    """An autopilot's parameter set; values live as ``(N, P)`` float rows (one per vehicle)."""

    spec: tuple
    bytewise: bool  # PX4: integers bytewise; ArduPilot: C cast

    @property
    def names(self):
        return [name for name, _, _ in self.spec]

    def index(self, name):
        return self.names.index(name)

    def type_of(self, index):
        return self.spec[index][1]

    def defaults(self, system_ids):
        """``(N, P)`` default values for vehicles with these MAVLink system ids."""
        ids = np.asarray(system_ids, dtype=float)
        return np.stack([ids if default == SYSTEM_ID else np.full(len(ids), float(default))
                         for _, _, default in self.spec], axis=1)

    def encode(self, index, value):
        """The float PARAM_VALUE carries for ``value``."""
        if self.type_of(index) == REAL32 or not self.bytewise:
            return float(value)
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]

    def decode(self, index, raw, param_type):
        """The value a PARAM_SET of ``raw`` (with the sender's ``param_type``) means, or None if
        the type does not match the parameter's (refused without echo, as the autopilots do)."""
        expected = self.type_of(index)
        if expected == REAL32:
            return float(raw) if param_type == REAL32 else None
        if param_type not in _INTEGER_TYPES:
            return None
        if self.bytewise:
            return float(struct.unpack("<i", struct.pack("<f", float(raw)))[0])
        return float(round(raw))

    def value_message(self, values, index):
        """PARAM_VALUE of parameter ``index`` given one vehicle's ``values`` (P,)."""
        name, param_type, _ = self.spec[index]
        return mavlink.MAVLink_param_value_message(name.encode(), self.encode(index, values[index]),
                                                   param_type, len(self.spec), index)


PX4_TABLE = ParameterTable(PX4, bytewise=True)
ARDUPILOT_TABLE = ParameterTable(ARDUPILOT, bytewise=False)


_COLUMNS = {}


def _columns(table, values, names):
    key = (id(table), names)
    if key not in _COLUMNS:  # names -> column indices, once per (table, names)
        _COLUMNS[key] = [table.index(name) for name in names]
    return [values[:, k] for k in _COLUMNS[key]]


def px4_settings(values):
    """``(N, SETTINGS_SIZE)`` commander settings of PX4 parameter rows ``(N, P)``."""
    t = PX4_TABLE
    (takeoff_alt, vmax, cruise, up, down, tko, land, rtl, loss, action, disarm_land,
     disarm_preflight) = _columns(t, values, ("MIS_TAKEOFF_ALT", "MPC_XY_VEL_MAX", "MPC_XY_CRUISE",
                                              "MPC_Z_VEL_MAX_UP", "MPC_Z_VEL_MAX_DN", "MPC_TKO_SPEED",
                                              "MPC_LAND_SPEED", "RTL_RETURN_ALT", "COM_OF_LOSS_T",
                                              "COM_OBL_RC_ACT", "COM_DISARM_LAND", "COM_DISARM_PRFLT"))
    s = np.zeros((values.shape[0], C.SETTINGS_SIZE))
    s[:, C.S_LOSS_TIMEOUT] = loss
    s[:, C.S_LOSS_ACTION] = np.select([action == 3, action == 4], [C.LossAction.RETURN, C.LossAction.LAND],
                                      C.LossAction.HOLD)
    s[:, C.S_VELOCITY_TIMEOUT] = np.inf
    s[:, C.S_NEEDS_STREAM] = 1.0  # OFFBOARD only while setpoints arrive (younger than COM_OF_LOSS_T)
    s[:, C.S_TAKEOFF_SPEED], s[:, C.S_LAND_SPEED] = tko, land
    s[:, C.S_DISARM_AFTER_LANDING], s[:, C.S_DISARM_PREFLIGHT] = disarm_land, disarm_preflight
    s[:, C.S_MAX_SPEED], s[:, C.S_CRUISE_SPEED] = vmax, cruise
    s[:, C.S_MAX_CLIMB], s[:, C.S_MAX_DESCENT] = up, down
    s[:, C.S_RETURN_ALTITUDE], s[:, C.S_TAKEOFF_ALTITUDE] = rtl, takeoff_alt
    s[:, C.S_AFTER_TAKEOFF] = C.Mode.HOLD
    s[:, C.S_WARMUP] = WARMUP
    s[:, C.S_HOLD_ON_ENTRY] = 0.0
    s[:, C.S_CLIMB_ON_TARGETS] = 1.0
    # Geofence (failsafe.cpp fromGfActParam: an unknown GF_ACTION warns; navigator checks every 200 ms).
    action, horizontal, vertical = _columns(t, values, ("GF_ACTION", "GF_MAX_HOR_DIST", "GF_MAX_VER_DIST"))
    s[:, C.S_FENCE_ACTION] = np.where(np.isin(action, np.arange(6)), action, FenceAction.WARN)
    s[:, C.S_FENCE_ALT_MAX] = np.where(vertical > 0.0, vertical, np.inf)
    s[:, C.S_FENCE_ALT_MIN] = -np.inf
    s[:, C.S_FENCE_RADIUS] = np.where(horizontal > 0.0, horizontal, np.inf)
    s[:, C.S_FENCE_ZONES] = 1.0
    s[:, C.S_FENCE_PERIOD] = 0.2
    s[:, C.S_FENCE_BACKUP] = s[:, C.S_FENCE_GIVE_UP] = np.inf
    return s


def ardupilot_settings(values):
    """``(N, SETTINGS_SIZE)`` commander settings of ArduPilot parameter rows ``(N, P)``."""
    t = ARDUPILOT_TABLE
    speed, up, down, land, rtl, disarm_delay, guided_timeout = _columns(
        t, values, ("WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "LAND_SPEED", "RTL_ALT",
                    "DISARM_DELAY", "GUID_TIMEOUT"))
    s = np.zeros((values.shape[0], C.SETTINGS_SIZE))
    s[:, C.S_LOSS_TIMEOUT] = np.inf  # GUIDED keeps its last target; velocity targets time out
    s[:, C.S_LOSS_ACTION] = C.LossAction.HOLD
    s[:, C.S_VELOCITY_TIMEOUT] = guided_timeout
    s[:, C.S_NEEDS_STREAM] = 0.0
    s[:, C.S_TAKEOFF_SPEED] = up / 100.0
    s[:, C.S_LAND_SPEED] = land / 100.0
    s[:, C.S_DISARM_AFTER_LANDING] = 1.0  # LAND disarms once landed
    s[:, C.S_DISARM_PREFLIGHT] = disarm_delay
    s[:, C.S_MAX_SPEED] = s[:, C.S_CRUISE_SPEED] = speed / 100.0
    s[:, C.S_MAX_CLIMB], s[:, C.S_MAX_DESCENT] = up / 100.0, down / 100.0
    s[:, C.S_RETURN_ALTITUDE] = rtl / 100.0
    s[:, C.S_TAKEOFF_ALTITUDE] = 2.5
    s[:, C.S_AFTER_TAKEOFF] = C.Mode.OFFBOARD  # GUIDED, holding the takeoff point
    s[:, C.S_WARMUP] = WARMUP
    s[:, C.S_HOLD_ON_ENTRY] = 1.0
    s[:, C.S_CLIMB_ON_TARGETS] = 0.0  # landed in GUIDED, targets wait for MAV_CMD_NAV_TAKEOFF
    # Geofence (AC_Fence.cpp; ArduCopter/fence.cpp: checked at 25 Hz, SmartRTL not simulated).
    enable, types, action, alt_max, alt_min, radius, margin = _columns(
        t, values, ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_ALT_MIN", "FENCE_RADIUS",
                    "FENCE_MARGIN"))
    on, types = enable != 0, types.astype(int)
    copter = np.select([action == 0, action == 2, action == 4, action == 5],
                       [FenceAction.WARN, FenceAction.LAND, FenceAction.HOLD, FenceAction.LAND], FenceAction.RETURN)
    s[:, C.S_FENCE_ACTION] = np.where(on, copter, FenceAction.NONE)
    s[:, C.S_FENCE_ALT_MAX] = np.where(on & (types & ALT_MAX != 0), alt_max, np.inf)
    s[:, C.S_FENCE_ALT_MIN] = np.where(on & (types & ALT_MIN != 0), alt_min, -np.inf)
    s[:, C.S_FENCE_RADIUS] = np.where(on & (types & CIRCLE != 0), radius, np.inf)
    s[:, C.S_FENCE_ZONES] = on & (types & POLYGON != 0)
    s[:, C.S_FENCE_PERIOD] = 0.04
    s[:, C.S_FENCE_MARGIN] = margin
    s[:, C.S_FENCE_BACKUP] = 20.0  # AC_FENCE_ALT_MAX_BACKUP_DISTANCE, _ALT_MIN_, Copter's _CIRCLE_RADIUS_
    s[:, C.S_FENCE_GIVE_UP] = 100.0  # AC_FENCE_GIVE_UP_DISTANCE
    s[:, C.S_FENCE_STATUS] = on
    return s
