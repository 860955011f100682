"""What a MAVLink target message asks a simulated vehicle for, as a commander target in the world
frame (``drake_vrb.vehicles.commander``: ENU, m, m/s, m/s^2, rad; NaN = not controlled).

* SET_POSITION_TARGET_LOCAL_NED: position, velocity, acceleration, yaw and yaw rate per the
  type_mask, in LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED or BODY_OFFSET_NED (body frames turn by
  the vehicle's heading); PX4 takes each axis, ArduCopter a vector only with all three axes.
* SET_ATTITUDE_TARGET: an attitude (the NED/FRD quaternion as ENU/FLU ZYX angles) with an
  optional yaw-rate feed-forward, or -- with the attitude ignored -- body rates, and a
  collective thrust (PX4's ``handle_message_set_attitude_target``: thrust_body's -z for a
  multicopter when THRUST_BODY_SET, else ``thrust``; a fraction of the maximum). ArduCopter's
  GUIDED reads that thrust as a climb rate (:func:`thrust_as_climb_rate`).
"""

import math

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink import frames, modes
from drake_vrb.vehicles import commander as C

# ATTITUDE_TARGET_TYPEMASK bits (set = ignored, except THRUST_BODY_SET)
RATE_BITS = (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
             mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
             mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
RATES_IGNORE = sum(RATE_BITS)
ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
THRUST_BODY_SET = 32  # ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET (common.xml; not in this pymavlink)


def position_target(message, here, heading, origin, per_axis=True):
    """SET_POSITION_TARGET_LOCAL_NED -> ``(TARGET_SIZE,)`` world-frame target, or None when it
    controls nothing (with ``per_axis`` False, a vector with a missing axis is nothing) or its
    frame is not a local one. ``here``: the vehicle's local NED position, ``heading`` its NED
    yaw, ``origin`` the world position of its local NED origin."""
    if message.coordinate_frame not in modes.LOCAL_FRAMES:
        return None
    p, v, a, yaw, yaw_rate = modes.masked_target(
        message.type_mask, (message.x, message.y, message.z), (message.vx, message.vy, message.vz),
        (message.afx, message.afy, message.afz), message.yaw, message.yaw_rate)
    if not per_axis:
        p, v, a = (vector if np.all(np.isfinite(vector)) else np.full(3, np.nan) for vector in (p, v, a))
    if np.all(np.isnan(np.concatenate([p, v, a]))):
        return None
    if message.coordinate_frame in (modes.FRAME_BODY_NED, modes.FRAME_BODY_OFFSET_NED):
        v, a = _rotate_by_heading(v, heading), _rotate_by_heading(a, heading)
    if message.coordinate_frame == modes.FRAME_BODY_OFFSET_NED:
        p = _rotate_by_heading(p, heading) + here
    elif message.coordinate_frame == modes.FRAME_LOCAL_OFFSET_NED:
        p = p + here
    target = np.full(C.TARGET_SIZE, np.nan)
    target[0:3] = origin + frames.ned_to_enu(p)
    target[3:6] = frames.ned_to_enu(v)
    target[6:9] = frames.ned_to_enu(a)
    target[9] = frames.yaw_ned_to_enu(yaw) if np.isfinite(yaw) else np.nan
    target[10] = -yaw_rate
    return target


def attitude_target(message):
    """SET_ATTITUDE_TARGET -> ``(TARGET_SIZE,)`` target (module docstring), or None if it
    controls nothing or is not finite."""
    mask = message.type_mask
    target = np.full(C.TARGET_SIZE, np.nan)
    if not mask & ATTITUDE_IGNORE:
        q = np.asarray(message.q, dtype=float)
        if not (np.all(np.isfinite(q)) and np.dot(q, q) > 0.5):
            return None
        roll, pitch, yaw = frames.enu_rpy_from_ned_quaternion(q[None])[0]
        target[C.T_ATTITUDE], target[9] = (roll, pitch), yaw
        if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE:
            target[10] = -message.body_yaw_rate  # FRD z down -> FLU z up
    elif mask & RATES_IGNORE != RATES_IGNORE:
        rates = np.array([message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate])
        rates[[bool(mask & bit) for bit in RATE_BITS]] = 0.0
        target[C.T_BODY_RATES] = frames.flu_to_frd(rates)  # the same reflection both ways
    else:
        return None
    if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        target[C.T_THRUST] = -message.thrust_body[2] if mask & THRUST_BODY_SET else message.thrust
    return None if np.any(np.isinf(target)) else target


def thrust_as_climb_rate(target, max_climb, max_descent):
    """ArduCopter GUIDED (GUID_OPTIONS bit 3 clear): an attitude target's thrust is a climb rate,
    0 = full descent speed, 0.5 = hold (also without a thrust), 1 = full climb speed."""
    thrust = 0.5 if np.isnan(target[C.T_THRUST]) else min(max(target[C.T_THRUST], 0.0), 1.0)
    target[5] = 2.0 * (thrust - 0.5) * (max_climb if thrust >= 0.5 else max_descent)
    target[C.T_THRUST] = np.nan
    return target


def _rotate_by_heading(vector, heading):
    """Body-aligned (forward, right, down) -> NED by the heading; an axis pair with a NaN
    stays NaN."""
    c, s = math.cos(heading), math.sin(heading)
    out = np.array([c * vector[0] - s * vector[1], s * vector[0] + c * vector[1], vector[2]])
    if np.isnan(vector[0]) or np.isnan(vector[1]):
        out[:2] = np.nan
    return out
