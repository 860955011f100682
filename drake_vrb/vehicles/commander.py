"""The simulated vehicles' commander and navigator: arming, flight modes, takeoff, landing,
offboard targets and their loss, landing detection and auto-disarm -- what a ground station
observes of PX4's ``commander`` / ``navigator`` or ArduCopter's mode logic, without the MAVLink
encoding (``drake_vrb.vehicles.autopilots`` maps modes, commands and parameters to it).

The commander's state is one row of :data:`STATE_SIZE` numbers per vehicle (kept as discrete
state in the Context by ``MavlinkVehicles``): the layout is the ``C_*`` indices below. All
targets are in the world frame (ENU, m, m/s, m/s^2, ENU yaw rad), NaN = not controlled. Times
are the vehicle's own clock (simulated seconds): with ``--speedup K`` loss timeouts and
auto-disarm delays run K times faster than the wall clock, like everything else on board.

Settings (``S_*``, one row per vehicle) are the flavour-free values the commander reads; each
autopilot flavour computes them from its parameters (PX4's COM_OF_LOSS_T, ArduPilot's
GUID_TIMEOUT, ...).

Offboard entry follows current PX4 (``commander/HealthAndArmingChecks/checks/offboardCheck.cpp``
and ``commander/UserModeIntention.cpp``): offboard is available while the last setpoint is
younger than COM_OF_LOSS_T (one setpoint is enough: MAVSDK's ``set_position_ned`` then
``start``), a switch is refused only while armed (disarmed, any mode may be selected, and
arming in OFFBOARD then needs the stream). The "more than a second of setpoints above 2 Hz"
of PX4's older documentation is not what the autopilot checks.

Actions (:func:`arm`, :func:`disarm`, :func:`set_mode`, :func:`takeoff`, :func:`land`,
:func:`offboard_target`) change one row and return ``(accepted, reason)``; :func:`step`
advances all rows at once from the airframes' states; :func:`onboard_setpoints` gives the
onboard controller's setpoints (``drake_vrb.vehicles.onboard_control``).
"""

import enum

import numpy as np

from drake_vrb.vehicles.onboard_control import SETPOINT_SIZE, SP_ATTITUDE


class Mode(enum.IntEnum):
    """Flight modes. PX4 AUTO.LOITER / ArduCopter LOITER or BRAKE = HOLD; PX4 OFFBOARD /
    ArduCopter GUIDED = OFFBOARD."""

    HOLD = 0
    TAKEOFF = 1
    LAND = 2
    RETURN = 3
    OFFBOARD = 4
    POSITION = 5  # PX4 POSCTL / ArduCopter POSHOLD without sticks: holds


class Landed(enum.IntEnum):
    """MAV_LANDED_STATE."""

    UNDEFINED = 0
    ON_GROUND = 1
    IN_AIR = 2
    TAKEOFF = 3
    LANDING = 4


class LossAction(enum.IntEnum):
    """What the vehicle does when its offboard stream is lost (PX4 COM_OBL_RC_ACT)."""

    HOLD = 0
    LAND = 1
    RETURN = 2


# Plain ints for the vectorized code (attribute access on an IntEnum class is slow).
HOLD, TAKEOFF, LAND, RETURN, OFFBOARD, POSITION = (int(m) for m in Mode)
ON_GROUND, IN_AIR, TAKING_OFF, LANDING = (int(Landed.ON_GROUND), int(Landed.IN_AIR), int(Landed.TAKEOFF),
                                          int(Landed.LANDING))

# A target: p (3), v (3), a (3), yaw, yaw_rate, then an attitude target's roll and pitch (ZYX
# with the yaw above), body rates (FLU, 3) and collective thrust (a fraction of the maximum).
TARGET_SIZE = 17
T_ATTITUDE, T_BODY_RATES, T_THRUST = slice(11, 13), slice(13, 16), 16
(C_ARMED, C_MODE, C_LANDED, C_TOOK_OFF, C_ARMED_AT, C_GROUND_SINCE, C_TARGET_TIME,
 C_TAKEOFF_Z, C_HOME_X, C_HOME_Y, C_HOME_Z, C_BOOT_TIME, C_FAILSAFES, C_TARGET_TIMEOUTS,
 C_MODE_VARIANT) = range(15)
C_TARGET = slice(15, 15 + TARGET_SIZE)  # the last offboard target received
C_ACTIVE = slice(C_TARGET.stop, C_TARGET.stop + TARGET_SIZE)  # what the controller tracks now
C_HOLD = slice(C_ACTIVE.stop, C_ACTIVE.stop + 4)  # x, y, z, yaw of HOLD / LAND / TAKEOFF
# The geofence (``drake_vrb.vehicles.geofence``): breached fences (bits), breaches counted, when
# the present breach began and the last check, the floor's auto-enable, PX4's hold after a breach,
# and ArduPilot's backup fences (the excess past max altitude, home circle and min altitude that
# is a breach again).
(C_FENCE_BREACHES, C_FENCE_COUNT, C_FENCE_TIME, C_FENCE_CHECKED, C_FENCE_FLOOR,
 C_FENCE_HOLDING) = range(C_HOLD.stop, C_HOLD.stop + 6)
C_FENCE_BACKUP = slice(C_HOLD.stop + 6, C_HOLD.stop + 9)
STATE_SIZE = C_FENCE_BACKUP.stop

(S_LOSS_TIMEOUT, S_LOSS_ACTION, S_VELOCITY_TIMEOUT, S_NEEDS_STREAM, S_TAKEOFF_SPEED, S_LAND_SPEED,
 S_DISARM_AFTER_LANDING, S_DISARM_PREFLIGHT, S_MAX_SPEED, S_CRUISE_SPEED, S_MAX_CLIMB, S_MAX_DESCENT,
 S_RETURN_ALTITUDE, S_TAKEOFF_ALTITUDE, S_AFTER_TAKEOFF, S_WARMUP, S_HOLD_ON_ENTRY, S_CLIMB_ON_TARGETS) = range(18)
# The geofence's (``drake_vrb.vehicles.geofence``): its action (a FenceAction), limits above home
# (inf / -inf: off), the home circle's radius (inf: off), whether uploaded zones count, the check
# period, the margin above the floor that enables it, the backup and give-up distances, and
# whether FENCE_STATUS is sent (ArduPilot).
(S_FENCE_ACTION, S_FENCE_ALT_MAX, S_FENCE_ALT_MIN, S_FENCE_RADIUS, S_FENCE_ZONES, S_FENCE_PERIOD, S_FENCE_MARGIN,
 S_FENCE_BACKUP, S_FENCE_GIVE_UP, S_FENCE_STATUS) = range(18, 28)
SETTINGS_SIZE = 28

LANDED_AFTER = 0.3  # s on the ground before a landing is detected
ON_GROUND_HEIGHT = 0.05  # m above the ground
CLIMB_DEMAND = 0.2  # m: a target this far above the ground spools the motors up


def initial_state(positions, yaws, t=0.0):
    """``(N, STATE_SIZE)`` rows of disarmed vehicles on the ground at ``positions`` (N, 3) with
    headings ``yaws`` (N,): mode HOLD, home = the spawn point, booted at ``t``."""
    positions = np.atleast_2d(np.asarray(positions, dtype=float))
    n = positions.shape[0]
    x = np.full((n, STATE_SIZE), np.nan)
    x[:, [C_ARMED, C_TOOK_OFF, C_FAILSAFES, C_TARGET_TIMEOUTS, C_MODE_VARIANT, C_FENCE_BREACHES, C_FENCE_COUNT,
          C_FENCE_FLOOR, C_FENCE_HOLDING]] = 0.0
    x[:, C_FENCE_BACKUP] = 0.0
    x[:, C_MODE] = Mode.HOLD
    x[:, C_LANDED] = Landed.ON_GROUND
    x[:, C_ARMED_AT] = x[:, C_GROUND_SINCE] = t
    x[:, [C_HOME_X, C_HOME_Y, C_HOME_Z]] = positions
    x[:, C_BOOT_TIME] = t
    x[:, C_HOLD] = np.c_[positions, np.asarray(yaws, dtype=float).reshape(n)]
    return x


def is_healthy(row, t, settings):
    """Position estimate valid: the simulated EKF needs ``S_WARMUP`` s after boot."""
    return t - row[C_BOOT_TIME] >= settings[S_WARMUP]


def _hold_here(row, airframe_state):
    row[C_HOLD] = [*airframe_state[0:3], airframe_state[5]]


def stream_ok(row, t, settings):
    """The offboard stream is alive: the last target is younger than the loss timeout (PX4's
    offboardCheck: ``now < timestamp + COM_OF_LOSS_T``)."""
    return t - row[C_TARGET_TIME] < settings[S_LOSS_TIMEOUT]  # NaN (never) is not alive


def arm(row, t, settings, force=False):
    if row[C_ARMED]:
        return True, ""
    if not force:
        if not is_healthy(row, t, settings):
            return False, "Arming denied: position estimate not valid yet"
        if row[C_LANDED] != Landed.ON_GROUND:
            return False, "Arming denied: not landed"
        if row[C_MODE] == Mode.OFFBOARD and np.isfinite(settings[S_LOSS_TIMEOUT]) \
                and not stream_ok(row, t, settings):
            return False, "Arming denied: no offboard signal"
    row[C_ARMED] = 1.0
    row[C_ARMED_AT] = t
    row[C_TOOK_OFF] = 0.0
    return True, ""


def disarm(row, force=False):
    if not row[C_ARMED]:
        return True, ""
    if not force and row[C_LANDED] != Landed.ON_GROUND:
        return False, "Disarming denied: not landed"
    row[C_ARMED] = 0.0
    return True, ""


def set_mode(row, mode, t, settings, airframe_state):
    """Switch to ``mode`` (a :class:`Mode`); returns ``(accepted, reason)``."""
    mode = Mode(mode)
    if mode == Mode.OFFBOARD:
        # PX4 lets any mode be selected while disarmed; armed, the mode must be able to run.
        if settings[S_NEEDS_STREAM] and row[C_ARMED] and row[C_MODE] != Mode.OFFBOARD \
                and not (is_healthy(row, t, settings) and stream_ok(row, t, settings)):
            return False, "Switching to Offboard is currently not available"
        if not settings[S_NEEDS_STREAM] and not is_healthy(row, t, settings):
            return False, "Mode change failed: GUIDED requires position"
        if settings[S_HOLD_ON_ENTRY] and row[C_MODE] != Mode.OFFBOARD:
            # ArduCopter GUIDED starts by holding where it is.
            row[C_TARGET] = np.nan
            row[C_TARGET][[0, 1, 2, 9]] = [*airframe_state[0:3], airframe_state[5]]
            row[C_TARGET_TIME] = t
    elif mode == Mode.TAKEOFF:
        return takeoff(row, np.nan, t, settings, airframe_state)
    elif mode == Mode.RETURN and row[C_LANDED] == Landed.ON_GROUND:
        return False, "Return denied: landed"
    if mode in (Mode.HOLD, Mode.POSITION, Mode.LAND, Mode.RETURN) and row[C_MODE] != mode:
        _hold_here(row, airframe_state)
    row[C_MODE] = mode
    return True, ""


def takeoff(row, altitude, t, settings, airframe_state):
    """Climb vertically to world height ``altitude`` (NaN: S_TAKEOFF_ALTITUDE above home)."""
    if not row[C_ARMED]:
        return False, "Takeoff denied: disarmed"
    target = row[C_HOME_Z] + settings[S_TAKEOFF_ALTITUDE] if np.isnan(altitude) else float(altitude)
    row[C_TAKEOFF_Z] = target
    _hold_here(row, airframe_state)
    row[C_ACTIVE] = np.nan
    row[C_ACTIVE][2] = airframe_state[2]  # the ramp starts where the vehicle is
    row[C_MODE] = Mode.TAKEOFF
    return True, ""


def land(row, airframe_state):
    if row[C_MODE] != Mode.LAND:
        _hold_here(row, airframe_state)
    row[C_MODE] = Mode.LAND
    return True, ""


def offboard_target(row, target, t):
    """Store a streamed target (``(TARGET_SIZE,)`` world frame, NaN = not controlled)."""
    row[C_TARGET] = target
    row[C_TARGET_TIME] = t


def step(x, airframe_state, settings, t, dt):
    """Advance every vehicle's commander by ``dt`` at time ``t`` (vectorized).

    Args:
        x: ``(N, STATE_SIZE)`` commander rows (a copy is returned).
        airframe_state: ``(N, 12)`` Drake states of the airframes.
        settings: ``(N, SETTINGS_SIZE)``.
    Returns:
        ``(x, events)``: the new rows and ``[(vehicle index, severity, text)]`` for the
        STATUSTEXTs the autopilot would send (severity: MAV_SEVERITY number).
    """
    x = np.array(x, dtype=float)
    s = settings
    events = []
    p, v, yaw = airframe_state[:, 0:3], airframe_state[:, 6:9], airframe_state[:, 5]
    armed = x[:, C_ARMED] > 0.5
    mode = x[:, C_MODE]

    # Offboard stream lost (PX4 COM_OF_LOSS_T): failsafe.
    age = t - x[:, C_TARGET_TIME]
    lost = armed & (mode == OFFBOARD) & ~(age < s[:, S_LOSS_TIMEOUT])
    for i in np.flatnonzero(lost):
        events.append((int(i), 4, "Failsafe activated: offboard signal lost"))
        x[i, C_FAILSAFES] += 1
        action = LossAction(int(s[i, S_LOSS_ACTION]))
        next_mode = {LossAction.HOLD: HOLD, LossAction.LAND: LAND, LossAction.RETURN: RETURN}[action]
        x[i, C_HOLD] = [*p[i], yaw[i]]
        x[i, C_MODE] = next_mode
    # ArduCopter GUID_TIMEOUT: a velocity or acceleration target that is not renewed stops.
    free = np.isnan(x[:, C_TARGET.start])
    stale = armed & (x[:, C_MODE] == OFFBOARD) & free & (age > s[:, S_VELOCITY_TIMEOUT])
    for i in np.flatnonzero(stale):
        x[i, C_TARGET] = np.nan
        x[i, C_TARGET][[0, 1, 2, 9]] = [*p[i], yaw[i]]
        x[i, C_TARGET_TIMEOUTS] += 1

    # Targets per mode.
    mode = x[:, C_MODE]
    active = np.full((x.shape[0], TARGET_SIZE), np.nan)
    hold = x[:, C_HOLD]
    holding = (mode == HOLD) | (mode == POSITION)
    active[holding, 0:3] = hold[holding, 0:3]
    active[holding, 6:9] = 0.0
    active[:, 9] = hold[:, 3]
    offboard = mode == OFFBOARD
    active[offboard] = x[offboard, C_TARGET]
    # TAKEOFF: a vertical ramp at the takeoff speed to the takeoff height.
    rising = mode == TAKEOFF
    z_ramp = np.minimum(x[:, C_ACTIVE.start + 2] + s[:, S_TAKEOFF_SPEED] * dt, x[:, C_TAKEOFF_Z])
    active[rising, 0:2] = hold[rising, 0:2]
    active[rising, 2] = z_ramp[rising]
    active[rising, 3:5] = 0.0
    active[rising, 5] = np.where(z_ramp[rising] < x[rising, C_TAKEOFF_Z], s[rising, S_TAKEOFF_SPEED], 0.0)
    done = rising & (z_ramp >= x[:, C_TAKEOFF_Z]) & (np.abs(p[:, 2] - x[:, C_TAKEOFF_Z]) < 0.1)
    for i in np.flatnonzero(done):
        events.append((int(i), 6, "Takeoff complete"))
        x[i, C_HOLD] = [*hold[i, 0:2], x[i, C_TAKEOFF_Z], hold[i, 3]]
        after = Mode(int(s[i, S_AFTER_TAKEOFF]))
        x[i, C_MODE] = after
        if after == OFFBOARD:  # ArduCopter: GUIDED, holding the takeoff point
            x[i, C_TARGET] = np.nan
            x[i, C_TARGET][[0, 1, 2, 9]] = x[i, C_HOLD]
            x[i, C_TARGET_TIME] = t
    # LAND: descend at the land speed above the hold point.
    landing = mode == LAND
    active[landing, 0:2] = hold[landing, 0:2]
    active[landing, 3:5] = 0.0
    active[landing, 5] = -s[landing, S_LAND_SPEED]
    # RETURN: climb to the return altitude, fly home, land.
    returning = np.flatnonzero(mode == RETURN)
    for i in returning:
        home = x[i, [C_HOME_X, C_HOME_Y, C_HOME_Z]]
        altitude = max(home[2] + s[i, S_RETURN_ALTITUDE], hold[i, 2])
        if abs(p[i, 2] - altitude) > 0.3 and np.hypot(*(p[i, :2] - home[:2])) > 0.5:
            active[i, 0:3] = [hold[i, 0], hold[i, 1], altitude]
        elif np.hypot(*(p[i, :2] - home[:2])) > 0.5:
            active[i, 0:3] = [home[0], home[1], altitude]
            x[i, C_HOLD.start + 2] = altitude
        else:
            x[i, C_HOLD] = [home[0], home[1], p[i, 2], yaw[i]]
            x[i, C_MODE] = LAND
        active[i, 6:9] = 0.0
    x[:, C_ACTIVE] = active

    # Landing detection, took-off flag and auto-disarm.
    height = p[:, 2] - x[:, C_HOME_Z]
    on_ground = (height < ON_GROUND_HEIGHT) & (np.abs(v[:, 2]) < 0.2)
    x[:, C_GROUND_SINCE] = np.where(on_ground, np.where(np.isnan(x[:, C_GROUND_SINCE]), t, x[:, C_GROUND_SINCE]),
                                    np.nan)
    grounded_for = t - x[:, C_GROUND_SINCE]
    airborne = armed & ~on_ground
    x[airborne, C_TOOK_OFF] = 1.0
    landed_now = on_ground & (grounded_for >= LANDED_AFTER)
    for i in np.flatnonzero(armed & landed_now & (x[:, C_LANDED] != ON_GROUND)):
        events.append((int(i), 6, "Landing detected"))
    flying = np.where(x[:, C_MODE] == TAKEOFF, TAKING_OFF,
                      np.where(x[:, C_MODE] == LAND, LANDING, IN_AIR))
    # Touching down: the previous state holds until the landing is detected.
    new_landed = np.where(landed_now, ON_GROUND, np.where(on_ground, x[:, C_LANDED], flying))
    x[:, C_LANDED] = np.where(armed, new_landed, np.where(on_ground, ON_GROUND, IN_AIR))
    took_off = x[:, C_TOOK_OFF] > 0.5
    since = np.where(took_off, grounded_for, t - x[:, C_ARMED_AT])
    delay = np.where(took_off, s[:, S_DISARM_AFTER_LANDING], s[:, S_DISARM_PREFLIGHT])
    auto_disarm = armed & (x[:, C_LANDED] == ON_GROUND) & (delay > 0) & (since >= delay)
    for i in np.flatnonzero(auto_disarm):
        x[i, C_ARMED] = 0.0
        events.append((int(i), 6, "Disarmed by auto disarm on land" if took_off[i]
                       else "Disarmed by auto preflight disarming"))
        if x[i, C_MODE] == LAND:
            x[i, C_MODE] = HOLD
            x[i, C_HOLD] = [*p[i], yaw[i]]
    return x, events


def onboard_setpoints(x, settings):
    """``(N, SETPOINT_SIZE)`` onboard controller setpoints (``drake_vrb.vehicles.onboard_control``)
    of commander rows ``x``: the active target, speed limits (cruise speed outside offboard), and
    the motors spinning while armed unless the vehicle sits on the ground with no target
    above it (PX4's takeoff handling: idle on the ground until asked to climb; attitude and
    rate targets spin them whenever armed). Without ``S_CLIMB_ON_TARGETS`` (ArduCopter: a
    landed vehicle in GUIDED stays on the ground until MAV_CMD_NAV_TAKEOFF) only a takeoff
    lifts a landed vehicle."""
    n = x.shape[0]
    out = np.full((n, SETPOINT_SIZE), np.nan)
    active = x[:, C_ACTIVE]
    out[:, 1:12] = active[:, 0:11]
    out[:, SP_ATTITUDE.start:] = active[:, T_ATTITUDE.start:]
    offboard = x[:, C_MODE] == OFFBOARD
    out[:, 12] = np.where(offboard, settings[:, S_MAX_SPEED], settings[:, S_CRUISE_SPEED])
    out[:, 13] = np.where(x[:, C_MODE] == TAKEOFF, settings[:, S_TAKEOFF_SPEED], settings[:, S_MAX_CLIMB])
    out[:, 14] = np.maximum(settings[:, S_MAX_DESCENT], np.where(x[:, C_MODE] == LAND, settings[:, S_LAND_SPEED], 0))
    ground = x[:, C_HOME_Z]
    climb = ((active[:, 2] > ground + CLIMB_DEMAND) | (np.isnan(active[:, 2]) & (active[:, 5] > 0.3))
             | ~np.isnan(active[:, T_ATTITUDE.start]) | ~np.isnan(active[:, T_BODY_RATES.start]))
    climb = (climb & (settings[:, S_CLIMB_ON_TARGETS] > 0)) | (x[:, C_MODE] == TAKEOFF)
    parked = x[:, C_LANDED] == ON_GROUND
    out[:, 0] = ((x[:, C_ARMED] > 0.5) & (~parked | climb)).astype(float)
    return out
