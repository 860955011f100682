"""The simulated vehicles' geofence: each vehicle checks itself against the fence uploaded to it
(``drake_vrb.vehicles.mission_transfer``) and against its fence parameters, and on a breach does
what its autopilot does.

:func:`check` runs for all vehicles at once, every ``S_FENCE_PERIOD`` s of the vehicle's clock
once the position estimate is valid -- PX4 every 200 ms (``Navigator::geofence_breach_check``),
ArduCopter at 25 Hz (``Copter::fence_checks_async``) -- and keeps four fences as bits (ArduPilot's
``AC_FENCE_TYPE_*``, ``drake_vrb.mavlink.fence``): the maximum altitude above home (PX4
GF_MAX_VER_DIST, ArduPilot FENCE_ALT_MAX), the circle about home (GF_MAX_HOR_DIST, FENCE_RADIUS),
the uploaded zones (inside every inclusion and outside every exclusion, :class:`VehicleFence`)
and ArduPilot's minimum altitude FENCE_ALT_MIN, whose floor is enabled once the vehicle is
FENCE_MARGIN above it and disabled while it lands, stands or is disarmed
(``AC_Fence::auto_enable_fence_floor``, ``get_auto_disable_fences``). A breach is new when a clear
fence is breached, or -- ArduPilot's backup fences -- when the vehicle goes 20 m past the excess of
its last new breach of an altitude or of the home circle; each new breach is counted. While PX4
holds after a breach, its breaches are only set, never cleared (``_time_loitering_after_gf_breach``:
a vehicle hovering on the boundary does not breach anew).

What a new breach does while armed is the flavour's (:class:`Px4Geofence`,
:class:`ArduPilotGeofence`); the vehicles take it edge-triggered, so a ground station may switch
the mode back afterwards, as both autopilots allow (PX4's failsafe takeover by a mode switch,
ArduCopter with FENCE_OPTIONS bit 0 clear). Both refuse to arm while a fence is breached.
"""

import dataclasses
import enum
import functools

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.fence import ALT_MAX, ALT_MIN, CIRCLE, POLYGON, fence_zones
from drake_vrb.mavlink.modes import COPTER_MODES
from drake_vrb.vehicles import commander as C

CRITICAL, WARNING, NOTICE = mavlink.MAV_SEVERITY_CRITICAL, mavlink.MAV_SEVERITY_WARNING, mavlink.MAV_SEVERITY_NOTICE
BACKED_UP = (ALT_MAX, CIRCLE, ALT_MIN)  # the fences with backups, in C_FENCE_BACKUP's order


class FenceAction(enum.IntEnum):
    """What a breach makes a vehicle do (the numbers are PX4's GF_ACTION)."""

    NONE = 0  # no checks (PX4 GF_ACTION 0, ArduPilot FENCE_ENABLE 0)
    WARN = 1  # status texts only (PX4 warning, ArduPilot report only)
    HOLD = 2  # PX4 Hold, ArduCopter Brake
    RETURN = 3
    TERMINATE = 4  # PX4 flight termination: the motors stop
    LAND = 5


@dataclasses.dataclass(frozen=True, eq=False)
class VehicleFence:
    """A fence a vehicle holds: ``items`` as uploaded (what a download returns) and ``zones``
    ``((inclusion, vertices (P, 2) or None, centre (2,) or None, radius), ...)`` in the world
    frame."""

    items: tuple
    zones: tuple

    def excess(self, xy):
        """``(M,)`` how far the points ``xy`` ``(M, 2)`` are out of the fence (m; > 0: breached,
        the largest excess over the zones; -inf without zones)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        out = np.full(len(xy), -np.inf)
        for inclusion, vertices, centre, radius in self.zones:
            if vertices is None:
                outside = np.linalg.norm(xy - centre, axis=1) - radius
            else:
                distance = polygon_distance(vertices, xy)
                outside = np.where(inside_polygon(vertices, xy), -distance, distance)
            out = np.maximum(out, outside if inclusion else -outside)
        return out

    def without(self, drop):
        """The fence with the zones at indices ``drop`` removed (its items kept)."""
        return VehicleFence(self.items, tuple(z for k, z in enumerate(self.zones) if k not in drop))


class FenceStore:
    """The fences of N vehicles (VehicleFence or None), abstract state of ``MavlinkVehicles``:
    immutable, so the Context's copies share it."""

    def __init__(self, fences):
        self.fences = tuple(fences)

    def __deepcopy__(self, memo):
        return self


@functools.lru_cache(maxsize=64)
def load_fence(items, reference):
    """The VehicleFence of fence items (a tuple of FenceItem) about the world frame's geodetic
    ``reference``, as PX4's loader reads them (``mavlink.fence.fence_zones``); cached, so that
    vehicles given the same fence share it."""
    zones = []
    for inclusion, zone in fence_zones(items, reference):
        if zone.polygon:
            zones.append((inclusion, np.asarray(zone.polygon, dtype=float), None, 0.0))
        else:
            zones.append((inclusion, None, np.asarray(zone.center, dtype=float), float(zone.radius)))
    return VehicleFence(tuple(items), tuple(zones))


def inside_polygon(vertices, xy):
    """``(M,)`` crossing-number test of points ``xy`` ``(M, 2)`` against the closed polygon
    ``vertices`` ``(P, 2)`` (PNPOLY, W. R. Franklin, as PX4's ``Geofence::insidePolygon``)."""
    a, b = vertices, np.roll(vertices, -1, axis=0)
    x, y = xy[:, None, 0], xy[:, None, 1]
    straddles = (a[:, 1] > y) != (b[:, 1] > y)
    rise = np.where(b[:, 1] == a[:, 1], 1.0, b[:, 1] - a[:, 1])
    crossing = a[:, 0] + (y - a[:, 1]) * (b[:, 0] - a[:, 0]) / rise
    return (straddles & (x < crossing)).sum(axis=1) % 2 == 1


def polygon_distance(vertices, xy):
    """``(M,)`` distance of points ``xy`` to the edges of the closed polygon ``vertices``."""
    a, d = vertices, np.roll(vertices, -1, axis=0) - vertices
    length2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    u = np.clip(np.einsum("mij,ij->mi", xy[:, None, :] - a, d) / length2, 0.0, 1.0)
    return np.linalg.norm(xy[:, None, :] - (a + u[..., None] * d), axis=2).min(axis=1)


def check(rows, airframes, settings, fences, t):
    """Check the vehicles that are due (module docstring), updating the fence columns of the
    commander rows ``rows`` ``(N, commander.STATE_SIZE)`` in place. ``airframes`` ``(N, 12)``,
    ``settings`` ``(N, commander.SETTINGS_SIZE)``, ``fences``: N VehicleFence or None.

    Returns ``[(index, new bits, previous bits, excess m)]`` for every vehicle with a new breach
    or whose breaches all cleared (new bits 0)."""
    due = (~(t - rows[:, C.C_FENCE_CHECKED] < settings[:, C.S_FENCE_PERIOD])
           & (settings[:, C.S_FENCE_ACTION] != FenceAction.NONE)
           & (t - rows[:, C.C_BOOT_TIME] >= settings[:, C.S_WARMUP]))
    index = np.flatnonzero(due)
    if not len(index):
        return []
    r, s, p = rows[index], settings[index], airframes[index, 0:3]
    rows[index, C.C_FENCE_CHECKED] = t
    height = p[:, 2] - r[:, C.C_HOME_Z]
    standing = (r[:, C.C_MODE] == C.LAND) | (r[:, C.C_LANDED] == C.ON_GROUND) | (r[:, C.C_ARMED] < 0.5)
    floor = ~standing & ((r[:, C.C_FENCE_FLOOR] > 0.5) | (height >= s[:, C.S_FENCE_ALT_MIN] + s[:, C.S_FENCE_MARGIN]))
    rows[index, C.C_FENCE_FLOOR] = floor
    excess = np.full((len(index), 4), -np.inf)  # max altitude, home circle, zones, min altitude
    excess[:, 0] = height - s[:, C.S_FENCE_ALT_MAX]
    excess[:, 1] = np.hypot(p[:, 0] - r[:, C.C_HOME_X], p[:, 1] - r[:, C.C_HOME_Y]) - s[:, C.S_FENCE_RADIUS]
    excess[:, 3] = np.where(floor, s[:, C.S_FENCE_ALT_MIN] - height, -np.inf)
    groups = {}
    for k, i in enumerate(index):
        if fences[i] is not None and s[k, C.S_FENCE_ZONES] > 0.5:
            groups.setdefault(id(fences[i]), (fences[i], []))[1].append(k)
    for fence, ks in groups.values():
        excess[ks, 2] = fence.excess(p[ks, :2])
    bits = np.array([ALT_MAX, CIRCLE, POLYGON, ALT_MIN])
    old = r[:, C.C_FENCE_BREACHES].astype(int)
    was = (old[:, None] & bits) != 0
    holding = (r[:, C.C_FENCE_HOLDING] > 0.5) & (r[:, C.C_MODE] == C.HOLD)
    rows[index, C.C_FENCE_HOLDING] = holding
    breached = (excess >= 0.0) | (was & holding[:, None])
    backup = np.c_[r[:, C.C_FENCE_BACKUP][:, :2], np.full(len(index), np.inf), r[:, C.C_FENCE_BACKUP][:, 2]]
    new = breached & (~was | (excess >= backup))
    backup = np.where(new, excess + np.where(new, s[:, C.S_FENCE_BACKUP][:, None], 0.0), backup)
    rows[index, C.C_FENCE_BACKUP.start:C.C_FENCE_BACKUP.stop] = backup[:, [0, 1, 3]]
    now = (breached * bits).sum(axis=1)
    rows[index, C.C_FENCE_BREACHES] = now
    rows[index, C.C_FENCE_COUNT] += new.sum(axis=1)
    began = (old == 0) & (now != 0)
    rows[index[began], C.C_FENCE_TIME] = t
    new_bits = (new * bits).sum(axis=1)
    new_excess = np.where(new, excess, -np.inf).max(axis=1)  # ArduPilot's get_breach_distance(new breaches)
    return [(int(index[k]), int(new_bits[k]), int(old[k]), float(new_excess[k]))
            for k in np.flatnonzero((new_bits != 0) | ((old != 0) & (now == 0)))]


def fence_names(bits):
    """ArduPilot's names of fences (``AC_Fence::get_fence_names``): "Max Alt and Polygon fences"."""
    names = [name for bit, name in ((ALT_MAX, "Max Alt"), (CIRCLE, "Circle"), (POLYGON, "Polygon"),
                                    (ALT_MIN, "Min Alt")) if bits & bit]
    joined = names[0] if len(names) == 1 else ", ".join(names[:-1]) + " and " + names[-1]
    return joined + (" fences" if len(names) > 1 else " fence")


class Px4Geofence:
    """PX4: the health check reports each breached fence (``HealthAndArmingChecks/checks/
    geofenceCheck.cpp``: "Geofence: exceeding maximum altitude above Home", "... maximum distance
    to Home", "... approaching or outside geofence") and blocks arming; the failsafe framework
    (``commander/failsafe/failsafe.cpp`` ``fromGfActParam``, ``framework.cpp``) takes GF_ACTION
    once when the vehicle becomes breached -- Hold at the current position (the navigator no
    longer predicts the breach; while it holds, the breach is latched), Return, Land or
    Terminate, falling back to Land when Return cannot run -- with "Failsafe activated". An
    uploaded zone that does not contain home, or, flying with an action, the vehicle, is
    discarded on loading (``Geofence::_updateFence``)."""

    TEXTS = {ALT_MAX: "Geofence: exceeding maximum altitude above Home",
             CIRCLE: "Geofence: exceeding maximum distance to Home",
             POLYGON: "Geofence: approaching or outside geofence"}

    def breached(self, autopilot, view, new, old, excess):
        for bit, text in self.TEXTS.items():
            if new & bit:
                view.events.append((CRITICAL, text))
        action = FenceAction(int(view.settings[C.S_FENCE_ACTION]))
        if old or action == FenceAction.WARN:
            return  # one failsafe per breach (checkFailsafe keeps the action it added)
        if action == FenceAction.TERMINATE:
            C.disarm(view.row, force=True)
        else:
            mode = {FenceAction.HOLD: C.Mode.HOLD, FenceAction.RETURN: C.Mode.RETURN}.get(action, C.Mode.LAND)
            if not autopilot.apply_mode(view, mode, 0.0)[0]:
                autopilot.apply_mode(view, C.Mode.LAND, 0.0)
            view.row[C.C_FENCE_HOLDING] = view.row[C.C_MODE] == C.HOLD
        view.events.append((CRITICAL, "Failsafe activated"))

    def cleared(self, view):
        pass

    def arm_refusal(self, view):
        bits = int(view.row[C.C_FENCE_BREACHES]) if view.settings[C.S_FENCE_ACTION] != FenceAction.NONE else 0
        return next((text for bit, text in self.TEXTS.items() if bits & bit), None)

    def loaded(self, view, fence):
        """The fence as PX4 keeps it: zones that exclude home or the flying vehicle dropped."""
        flying = view.row[C.C_LANDED] != C.ON_GROUND and view.settings[C.S_FENCE_ACTION] != FenceAction.NONE
        drop = []
        for k, zone in enumerate(fence.zones):
            single = VehicleFence((), (zone,))
            if single.excess(view.origin[None, :2])[0] > 0.0:
                view.events.append((CRITICAL, "Geofence invalid, doesn't contain Home position"))
                drop.append(k)
            elif flying and single.excess(view.airframe[None, :2])[0] > 0.0:
                view.events.append((CRITICAL, "Geofence invalid, doesn't contain current vehicle position"))
                drop.append(k)
        return fence.without(drop) if drop else fence


class ArduPilotGeofence:
    """ArduCopter (``ArduCopter/fence.cpp`` ``Copter::fence_check``, ``AC_Fence::record_breach``):
    every new breach is told ("Polygon fence breached", unless landed); unless FENCE_ACTION is
    report only, a landed vehicle disarms, one more than 100 m out lands, and otherwise 1 RTL,
    2 Land, 3 SmartRTL, 4 Brake, 5 SmartRTL -- each falling back to Land when it cannot run
    (SmartRTL is not simulated: 3 takes its RTL fallback, 5 lands); FENCE_STATUS goes out at once
    and "Fence breach cleared" when every fence is clear again. Arming is refused while breached
    ("Arm: Vehicle breaching Polygon fence", ``AC_Fence::pre_arm_check``)."""

    def breached(self, autopilot, view, new, old, excess):
        row = view.row
        landed = row[C.C_LANDED] == C.ON_GROUND
        if not landed:
            view.events.append((NOTICE, f"{fence_names(new)} breached"))
        action = FenceAction(int(view.settings[C.S_FENCE_ACTION]))
        if action == FenceAction.WARN:
            return
        if landed:
            C.disarm(row)
            return
        mode, variant = {FenceAction.HOLD: (C.Mode.HOLD, COPTER_MODES["BRAKE"]),
                         FenceAction.RETURN: (C.Mode.RETURN, COPTER_MODES["RTL"])}.get(action, (C.Mode.LAND, 0))
        if excess > view.settings[C.S_FENCE_GIVE_UP] or not autopilot.apply_mode(view, mode, float(variant))[0]:
            autopilot.apply_mode(view, C.Mode.LAND, float(COPTER_MODES["LAND"]))

    def cleared(self, view):
        if view.row[C.C_LANDED] != C.ON_GROUND:
            view.events.append((NOTICE, "Fence breach cleared"))

    def arm_refusal(self, view):
        bits = int(view.row[C.C_FENCE_BREACHES]) if view.settings[C.S_FENCE_ACTION] != FenceAction.NONE else 0
        return f"Arm: Vehicle breaching {fence_names(bits)}" if bits else None

    def loaded(self, view, fence):
        return fence
