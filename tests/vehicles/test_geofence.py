"""The simulated vehicles' geofence: containment against matplotlib's, the breach check's timing,
edges, counts, ArduPilot's floor and backup fences, what each autopilot does on a breach and
how it reports it (FENCE_STATUS, SYS_STATUS)."""

import numpy as np
import pytest
from matplotlib.path import Path
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.mavlink.fence import ALT_MAX, ALT_MIN, CIRCLE, POLYGON, fence_items
from drake_vrb.mavlink.modes import COPTER_MODES
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles import telemetry
from drake_vrb.vehicles.autopilots import ArduPilot, Px4
from drake_vrb.vehicles.geofence import check, fence_names, inside_polygon, load_fence, polygon_distance
from drake_vrb.vehicles.mission_transfer import Transfer
from drake_vrb.vehicles.telemetry import VehicleView

REFERENCE = (47.397742, 8.545594, 488.0)
SQUARE = FlightVolume(inclusion=FenceZone(polygon=[[-10, -10], [10, -10], [10, 10], [-10, 10]]),
                      exclusions=[FenceZone(center=[5.0, 5.0], radius=2.0)])


def test_containment_and_distance_against_independent_references():
    """Crossing numbers against matplotlib's Path on random non-convex polygons (points nearer an
    edge than 1e-9 m left out: there the two may differ); distances against 1,000 points along
    each edge (their spacing bounds the difference)."""
    rng = np.random.default_rng(7)
    for _ in range(30):
        sides = int(rng.integers(3, 12))
        angles = 2.0 * np.pi * (np.arange(sides) + rng.uniform(0.3, 0.7, sides)) / sides
        polygon = rng.uniform(1.0, 10.0, (sides, 1)) * np.c_[np.cos(angles), np.sin(angles)]
        points = rng.uniform(-12.0, 12.0, (100, 2))
        distance = polygon_distance(polygon, points)
        keep = distance > 1e-9
        np.testing.assert_array_equal(inside_polygon(polygon, points)[keep],
                                      Path(polygon).contains_points(points)[keep])
        u = np.linspace(0.0, 1.0, 1001)[:, None]
        edges = np.vstack([a + u * (b - a) for a, b in zip(polygon, np.roll(polygon, -1, axis=0))])
        dense = np.linalg.norm(points[:, None] - edges[None], axis=2).min(axis=1)
        spacing = np.linalg.norm(np.roll(polygon, -1, axis=0) - polygon, axis=1).max() / 1000
        assert np.all(dense >= distance - 1e-12) and np.all(dense <= distance + spacing)


def vehicles(autopilot, positions, params=None, fence=SQUARE, t=5.0):
    """Rows, airframes, settings and fences of vehicles (system ids 1..M) standing at their homes
    (origin) and now at ``positions`` (M, 3), armed and in the air."""
    positions = np.asarray(positions, dtype=float)
    m = len(positions)
    rows = C.initial_state(np.zeros((m, 3)), np.zeros(m))
    rows[:, C.C_ARMED], rows[:, C.C_LANDED], rows[:, C.C_MODE] = 1.0, C.Landed.IN_AIR, C.Mode.OFFBOARD
    values = autopilot.table.defaults(range(1, m + 1))
    for name, value in (params or {}).items():
        values[:, autopilot.table.index(name)] = value
    airframes = np.zeros((m, 12))
    airframes[:, :3] = positions
    held = load_fence(fence_items(fence, REFERENCE), REFERENCE) if fence is not None else None
    return rows, airframes, autopilot.settings(values), [held] * m, values


def test_px4_checks_every_200_ms_and_reports_each_breach_once():
    rows, airframes, settings, fences, _ = vehicles(Px4(), [[0, 0, 3], [0, 0, 6], [12, 0, 3], [5, 5, 3]],
                                                    {"GF_MAX_VER_DIST": 5.0})
    found = check(rows, airframes, settings, fences, 5.0)
    assert [(i, new, old) for i, new, old, _ in found] == [(1, ALT_MAX, 0), (2, POLYGON, 0), (3, POLYGON, 0)]
    # 2 m outside the square's east edge, and at the exclusion circle's centre (2 m in), to the
    # items' rounding to 1e-7 deg (0.56 cm).
    assert found[1][3] == pytest.approx(2.0, abs=0.006) and found[2][3] == pytest.approx(2.0, abs=0.006)
    np.testing.assert_array_equal(rows[:, C.C_FENCE_COUNT], [0, 1, 1, 1])
    airframes[2, :2] = [9.0, 0.0]
    assert check(rows, airframes, settings, fences, 5.1) == []  # not due before 200 ms
    airframes[2, :2] = [12.0, 0.0]
    assert check(rows, airframes, settings, fences, 5.25) == []  # still breached: nothing new
    airframes[1, 2], airframes[2, :2] = 4.0, [9.0, 0.0]
    assert [(i, new, old) for i, new, old, _ in check(rows, airframes, settings, fences, 5.5)] == [
        (1, 0, ALT_MAX), (2, 0, POLYGON)]
    np.testing.assert_array_equal(rows[:, C.C_FENCE_BREACHES], [0, 0, 0, POLYGON])
    airframes[1, 2] = 30.0  # far out again: one new breach (PX4 has no backup fences)
    assert [(i, new) for i, new, _, _ in check(rows, airframes, settings, fences, 5.75)] == [(1, ALT_MAX)]
    airframes[1, 2] = 60.0
    assert check(rows, airframes, settings, fences, 6.0) == []
    assert rows[1, C.C_FENCE_COUNT] == 2 and rows[1, C.C_FENCE_TIME] == pytest.approx(5.75)
    # GF_ACTION 0: no checks at all; GF_MAX_HOR_DIST: the circle about home.
    for params, expected in (({"GF_ACTION": 0}, []), ({"GF_MAX_HOR_DIST": 4.0}, [(0, CIRCLE)])):
        rows, airframes, settings, fences, _ = vehicles(Px4(), [[4.5, 0, 3]], params, fence=None)
        assert [(i, new) for i, new, _, _ in check(rows, airframes, settings, fences, 5.0)] == expected


def test_ardupilot_floor_backup_fences_and_enable():
    """FENCE_ALT_MIN is enabled once FENCE_MARGIN above it and off while landing; an altitude
    breach counts again 20 m past the last one (AC_FENCE_ALT_MAX_BACKUP_DISTANCE); FENCE_ENABLE 0
    checks nothing; at 25 Hz."""
    params = {"FENCE_ENABLE": 1, "FENCE_TYPE": ALT_MAX | POLYGON | ALT_MIN, "FENCE_ALT_MAX": 10.0,
              "FENCE_ALT_MIN": 1.0, "FENCE_MARGIN": 0.5}
    rows, airframes, settings, fences, _ = vehicles(ArduPilot(), [[0, 0, 1.2], [0, 0, 0.9]], params)
    assert check(rows, airframes, settings, fences, 5.0) == []  # below the floor, which is not enabled yet
    airframes[:, 2] = 2.0
    assert check(rows, airframes, settings, fences, 5.05) == [] and np.all(rows[:, C.C_FENCE_FLOOR] == 1)
    airframes[:, 2] = 0.9
    rows[1, C.C_MODE] = C.Mode.LAND  # landing: the floor is off
    assert [(i, new) for i, new, _, _ in check(rows, airframes, settings, fences, 5.1)] == [(0, ALT_MIN)]
    assert rows[1, C.C_FENCE_FLOOR] == 0
    t = 5.1
    for z, expected in ((10.5, [(0, ALT_MAX)]), (20.0, []), (30.4, []), (30.6, [(0, ALT_MAX)]), (4.0, [(0, 0)])):
        airframes[0, 2] = z
        t += 0.05
        assert [(i, bits) for i, bits, _, _ in check(rows, airframes, settings, fences, t)] == expected, z
    assert rows[0, C.C_FENCE_COUNT] == 3  # min alt, max alt, its backup
    rows, airframes, settings, fences, _ = vehicles(ArduPilot(), [[0, 0, 200.0]], {"FENCE_ENABLE": 0})
    assert check(rows, airframes, settings, fences, 5.0) == []
    assert fence_names(POLYGON) == "Polygon fence" and fence_names(ALT_MAX | POLYGON | ALT_MIN) == \
        "Max Alt, Polygon and Min Alt fences"


def view_of(autopilot, position, params, mode=C.Mode.OFFBOARD):
    rows, airframes, settings, fences, values = vehicles(autopilot, [position], params)
    rows[0, C.C_MODE] = mode
    found = check(rows, airframes, settings, fences, 5.0)
    view = VehicleView(0, 1, rows[0], values[0], settings[0], airframes[0], 5.0, np.zeros(3), REFERENCE,
                       fence=fences[0], transfer=Transfer())
    return view, found


@pytest.mark.parametrize("action, mode", [(1, C.Mode.OFFBOARD), (2, C.Mode.HOLD), (3, C.Mode.RETURN), (5, C.Mode.LAND)])
def test_px4_takes_gf_action_once_and_refuses_to_arm(action, mode):
    autopilot = Px4()
    view, [(_, new, old, excess)] = view_of(autopilot, [12.0, 3.0, 4.0], {"GF_ACTION": action})
    autopilot.missions.geofence.breached(autopilot, view, new, old, excess)
    assert view.row[C.C_MODE] == mode
    texts = [text for _, text in view.events]
    assert texts == ["Geofence: approaching or outside geofence"] + (["Failsafe activated"] if action > 1 else [])
    if mode == C.Mode.HOLD:  # at the current position: no prediction
        np.testing.assert_allclose(view.row[C.C_HOLD][:3], [12.0, 3.0, 4.0])
    view.row[C.C_MODE] = C.Mode.OFFBOARD  # the ground station takes over: a further breach does not undo it
    autopilot.missions.geofence.breached(autopilot, view, ALT_MAX, POLYGON, 1.0)
    assert view.row[C.C_MODE] == C.Mode.OFFBOARD
    view.row[C.C_ARMED], view.row[C.C_LANDED] = 0.0, C.Landed.ON_GROUND
    assert autopilot.arm_allowed(view) == (False, "Geofence: approaching or outside geofence")


def test_px4_terminates_and_ardupilot_acts_as_fence_action_says():
    autopilot = Px4()
    view, [(_, new, old, excess)] = view_of(autopilot, [12.0, 3.0, 4.0], {"GF_ACTION": 4})
    autopilot.missions.geofence.breached(autopilot, view, new, old, excess)
    assert not view.row[C.C_ARMED]  # the motors stop
    ardupilot = ArduPilot()
    cases = [(0, C.Mode.OFFBOARD, 0), (1, C.Mode.RETURN, None), (2, C.Mode.LAND, None), (3, C.Mode.RETURN, None),
             (4, C.Mode.HOLD, COPTER_MODES["BRAKE"]), (5, C.Mode.LAND, None)]
    for action, mode, variant in cases:
        params = {"FENCE_ENABLE": 1, "FENCE_ACTION": action}
        view, [(_, new, old, excess)] = view_of(ardupilot, [12.0, 3.0, 4.0], params)
        ardupilot.missions.geofence.breached(ardupilot, view, new, old, excess)
        assert view.events == [(mavlink.MAV_SEVERITY_NOTICE, "Polygon fence breached")]
        assert view.row[C.C_MODE] == mode, action
        assert variant is None or view.row[C.C_MODE_VARIANT] == variant
        assert ardupilot.custom_mode(view.row) == {C.Mode.OFFBOARD: 4, C.Mode.RETURN: 6, C.Mode.LAND: 9,
                                                    C.Mode.HOLD: 17}[mode]
    # More than 100 m out: land whatever the action; landed: disarm; cleared: said.
    view, [(_, new, old, excess)] = view_of(ardupilot, [150.0, 0.0, 4.0], {"FENCE_ENABLE": 1, "FENCE_ACTION": 4})
    assert excess == pytest.approx(140.0, abs=0.006)  # the fence's corners rounded to 1e-7 deg
    ardupilot.missions.geofence.breached(ardupilot, view, new, old, excess)
    assert view.row[C.C_MODE] == C.Mode.LAND
    view, [(_, new, old, excess)] = view_of(ardupilot, [12.0, 0.0, 0.0], {"FENCE_ENABLE": 1})
    view.row[C.C_LANDED] = C.Landed.ON_GROUND
    ardupilot.missions.geofence.breached(ardupilot, view, new, old, excess)
    assert not view.row[C.C_ARMED] and view.events == []
    assert ardupilot.arm_allowed(view) == (False, "Arm: Vehicle breaching Polygon fence")
    view.row[C.C_LANDED] = C.Landed.IN_AIR
    ardupilot.missions.geofence.cleared(view)
    assert view.events == [(mavlink.MAV_SEVERITY_NOTICE, "Fence breach cleared")]


def test_fence_status_and_sys_status_report_the_breach():
    """ArduPilot's FENCE_STATUS: breached, one breach, of the boundary, its time since boot; the
    SYS_STATUS GEOFENCE bit present and enabled, not healthy while breached. PX4 sends no
    FENCE_STATUS; with no fence at all the bit is neither present nor enabled."""
    geofence_bit = mavlink.MAV_SYS_STATUS_GEOFENCE
    view, _ = view_of(ArduPilot(), [12.0, 3.0, 4.0], {"FENCE_ENABLE": 1, "FENCE_ACTION": 4})
    status = telemetry.fence_status(view)
    assert (status.breach_status, status.breach_count, status.breach_type, status.breach_time) == (
        1, 1, mavlink.FENCE_BREACH_BOUNDARY, 5000)
    sys_status = telemetry.sys_status(view)
    assert sys_status.onboard_control_sensors_present & geofence_bit
    assert sys_status.onboard_control_sensors_enabled & geofence_bit
    assert not sys_status.onboard_control_sensors_health & geofence_bit
    view, _ = view_of(Px4(), [0.0, 0.0, 4.0], {})
    assert telemetry.fence_status(view) is None
    assert telemetry.sys_status(view).onboard_control_sensors_health & geofence_bit
    view.fence = None
    assert not telemetry.sys_status(view).onboard_control_sensors_present & geofence_bit
