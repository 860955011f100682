"""The simulated vehicles as third-party ground stations see them: MAVSDK flies one through its
public API -- MAVSDK-Python's own examples (offboard position, velocity, body velocity and
attitude, takeoff and land, mission upload, geofence), call for call as written upstream, their
sleeps divided by the vehicles' speed-up -- MAVProxy shows its mode and position, a signed link
obeys only signed commands, PX4's stream-loss failsafe holds a vehicle whose offboard stream
stops, and a vehicle flown out of its geofence takes its fence action."""

import contextlib
import math
import os
import pathlib
import select
import subprocess
import sys
import time

import numpy as np
import pytest
import scipy.signal
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.geofence import FenceType, Geofence, GeofenceData, Point, Polygon
from mavsdk.plugins.mission import Mission, MissionError, MissionItem, MissionPlan, MissionResult
from mavsdk.plugins.offboard import (
    Attitude,
    Offboard,
    OffboardError,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import open_udp_link, parse_udp_endpoints
from drake_vrb.mavlink.link_signing import LinkSigning
from drake_vrb.mavlink.modes import COPTER_MODES
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.ground_link import SwarmLink
from drake_vrb.vehicles.session import Session
from drake_vrb.vehicles.simulated import VEHICLE_PERIOD, PortLayout, vehicle_environment

KEY = bytes(range(32))


def wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def retry(call, tries=5):
    """MAVSDK commands right after discovery may time out once; retry as its examples do."""
    for attempt in range(tries):
        try:
            return call()
        except (ActionError, OffboardError):
            if attempt == tries - 1:
                raise
            time.sleep(0.3)


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_flies_a_simulated_vehicle(simulated_vehicles, vehicle_base_port, autopilot):
    base = vehicle_base_port
    simulated_vehicles(1, autopilot, layout=PortLayout(base, 0), speedup=3.0)
    with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        sdk.add_any_connection(f"udpin://127.0.0.1:{base}")
        system = sdk.first_autopilot(timeout_s=10.0)
        assert system is not None and system.get_system_id() == 1
        assert system.autopilot_type().name == {"px4": "PX4", "ardupilot": "ARDUPILOT"}[autopilot]
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(telemetry.health_all_ok, 10, "health_all_ok")
        assert telemetry.health().is_armable
        home = telemetry.home()
        assert home.latitude_deg == pytest.approx(47.397742, abs=1e-6)
        assert home.absolute_altitude_m == pytest.approx(488.0, abs=1e-3)
        action.set_takeoff_altitude(3.0)
        retry(action.arm)
        wait_for(telemetry.armed, 3, "armed")
        retry(action.takeoff)
        wait_for(lambda: -telemetry.position_velocity_ned().position.down_m > 2.7, 15, "takeoff to 3 m")
        position = telemetry.position_velocity_ned().position
        # One setpoint, then start at once (PX4: a setpoint younger than COM_OF_LOSS_T).
        offboard.set_position_ned(PositionNedYaw(position.north_m, position.east_m, position.down_m, 0.0))
        offboard.start()
        wait_for(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")
        offboard.set_position_ned(PositionNedYaw(4.0, -2.0, -4.0, 90.0))

        def at_target():
            p = telemetry.position_velocity_ned().position
            return math.dist((p.north_m, p.east_m, p.down_m), (4.0, -2.0, -4.0)) < 0.3

        wait_for(at_target, 15, "the position setpoint")
        wait_for(lambda: abs(telemetry.attitude_euler().yaw_deg - 90.0) < 5.0, 5, "yaw 90 deg")
        offboard.set_velocity_ned(VelocityNedYaw(0.0, 1.0, 0.0, 90.0))
        time.sleep(3.0 / 3.0)
        velocity = telemetry.position_velocity_ned().velocity
        assert velocity.east_m_s == pytest.approx(1.0, abs=0.15) and abs(velocity.north_m_s) < 0.15
        global_position = telemetry.position()
        assert global_position.relative_altitude_m == pytest.approx(4.0, abs=0.3)
        retry(offboard.stop)
        retry(action.land)
        wait_for(lambda: not telemetry.in_air(), 20, "on the ground")
        wait_for(lambda: not telemetry.armed(), 10, "auto-disarm after landing")


SPEEDUP = 4.0  # the vehicles' clock runs this much faster than the wall clock


class Drone:
    """A MAVSDK ground station on one simulated vehicle, named as MAVSDK-Python's examples name
    it (``drone.action``, ``drone.offboard``, ``drone.telemetry``, ``drone.mission``)."""

    def __init__(self, sdk, base):
        sdk.add_any_connection(f"udpin://127.0.0.1:{base}")
        self.system = sdk.first_autopilot(timeout_s=10.0)
        assert self.system is not None
        self.action, self.offboard = Action(self.system), Offboard(self.system)
        self.telemetry, self.mission = Telemetry(self.system), Mission(self.system)
        self.status_texts = []
        self.telemetry.subscribe_status_text(lambda status, _: self.status_texts.append(status.text))

    def sleep(self, seconds):
        """``asyncio.sleep(seconds)`` of the examples, in the vehicle's seconds."""
        time.sleep(seconds / SPEEDUP)

    def wait_for_global_position(self):
        wait_for(lambda: (lambda h: h.is_global_position_ok and h.is_home_position_ok)(self.telemetry.health()),
                 10, "a global position estimate")

    def ned(self):
        p = self.telemetry.position_velocity_ned()
        return (np.array([p.position.north_m, p.position.east_m, p.position.down_m]),
                np.array([p.velocity.north_m_s, p.velocity.east_m_s, p.velocity.down_m_s]))

    def yaw_deg(self):
        return self.telemetry.attitude_euler().yaw_deg


@contextlib.contextmanager
def drone_on(simulated_vehicles, base, autopilot="px4", parameters=None):
    thread = simulated_vehicles(1, autopilot, layout=PortLayout(base, 0), speedup=SPEEDUP, parameters=parameters)
    with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        yield Drone(sdk, base), thread


def heading_error_deg(yaw_deg, expected_deg):
    return abs((yaw_deg - expected_deg + 180.0) % 360.0 - 180.0)


@pytest.mark.slow
def test_mavsdk_example_offboard_position_ned(simulated_vehicles, vehicle_base_port):
    """examples/offboard_position_ned.py: arm, one setpoint, start at once (no stream first),
    then four position setpoints, each reached (0.3 m: the cascade settles to millimetres
    within the example's 10-15 s) with its heading (5 deg)."""
    with drone_on(simulated_vehicles, vehicle_base_port) as (drone, _):
        drone.wait_for_global_position()
        drone.action.arm()
        drone.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, 0.0, 0.0))
        drone.offboard.start()
        wait_for(lambda: drone.telemetry.flight_mode() == FlightMode.OFFBOARD, 3, "OFFBOARD")
        for (north, east, down, yaw), seconds in (((0.0, 0.0, -5.0, 0.0), 10), ((5.0, 0.0, -5.0, 90.0), 10),
                                                  ((5.0, 10.0, -5.0, 90.0), 15), ((0.0, 10.0, 0.0, 180.0), 10)):
            drone.offboard.set_position_ned(PositionNedYaw(north, east, down, yaw))
            drone.sleep(seconds)
            position, _ = drone.ned()
            assert np.linalg.norm(position - [north, east, down]) < 0.3, (north, east, down, position)
            assert heading_error_deg(drone.yaw_deg(), yaw) < 5.0
        drone.offboard.stop()
        wait_for(lambda: drone.telemetry.flight_mode() == FlightMode.HOLD, 3, "HOLD after offboard.stop()")
        wait_for(lambda: not drone.telemetry.armed(), 10, "auto-disarm on the ground")


def velocity_loop(kp, ki):
    """PX4's PI velocity loop on one axis (MPC_*_VEL_P_ACC, MPC_*_VEL_I_ACC), with the attitude
    and thrust loops taken as instantaneous: v / v_sp = (kp s + ki) / (s^2 + kp s + ki)."""
    return scipy.signal.lti([kp, ki], [1.0, kp, ki])


HORIZONTAL_LOOP = velocity_loop(1.8, 0.4)


@pytest.mark.slow
def test_mavsdk_example_offboard_velocity_ned(simulated_vehicles, vehicle_base_port):
    """examples/offboard_velocity_ned.py from the ground. The horizontal velocity at the end of
    each 4 s step is what PX4's PI velocity loop at its default gains predicts for the setpoint
    sequence (it overshoots 7 % 4 s after a step, so 2 m/s reads 2.14): to 0.1 m/s on the axis
    the step commands (the attitude loop's lag, 1/12 s at 2-4 m/s^2, and the telemetry's 10 Hz),
    to 0.2 m/s on the other, into which a 180 deg heading change flown at the same time couples
    up to 0.15 m/s (the cascade turns tilt and heading together; PX4 weights the heading down,
    MC_YAW_WEIGHT). Headings to 5 deg, the climb and descent rates to 0.1 m/s."""
    with drone_on(simulated_vehicles, vehicle_base_port) as (drone, _):
        drone.wait_for_global_position()
        drone.action.arm()
        drone.offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        drone.offboard.start()
        steps = (((0.0, 0.0, -2.0, 0.0), 4), ((2.0, 0.0, 0.0, 90.0), 4), ((-2.0, 0.0, 0.0, 270.0), 4),
                 ((0.0, -2.0, 0.0, 90.0), 4), ((0.0, 2.0, 0.0, 90.0), 4), ((0.0, 0.0, 0.0, 180.0), 2),
                 ((0.0, 0.0, 1.0, 0.0), 4))
        measured, heights = [], []
        for (north, east, down, yaw), seconds in steps:
            drone.offboard.set_velocity_ned(VelocityNedYaw(north, east, down, yaw))
            drone.sleep(seconds)
            position, velocity = drone.ned()
            measured.append(velocity)
            heights.append(-position[2])
            assert heading_error_deg(drone.yaw_deg(), yaw) < 5.0
        drone.offboard.stop()
    ends = np.cumsum([seconds for _, seconds in steps])
    t = np.linspace(0.0, ends[-1], 4001)
    setpoints = np.array([step[:3] for step, _ in steps])[np.searchsorted(ends, t, side="right").clip(max=6)]
    measured = np.array(measured)
    commanded = np.diff(np.array([(0.0, 0.0, 0.0)] + [step[:3] for step, _ in steps]), axis=0) != 0.0
    for axis in (0, 1):
        _, predicted, _ = scipy.signal.lsim(HORIZONTAL_LOOP, setpoints[:, axis], t)
        error = np.abs(measured[:, axis] - np.interp(ends, t, predicted))
        assert np.all(error < np.where(commanded[:, axis], 0.1, 0.2)), (axis, error)
    assert measured[0, 2] == pytest.approx(-2.0, abs=0.1) and measured[-1, 2] == pytest.approx(1.0, abs=0.1)
    assert heights[-1] == pytest.approx(heights[-2] - 4.0, abs=0.5)  # 4 s down at 1 m/s


@pytest.mark.slow
def test_mavsdk_example_offboard_velocity_body(simulated_vehicles, vehicle_base_port):
    """examples/offboard_velocity_body.py: climb while turning at 60 deg/s, back, then circles
    at 5 m/s forward (and sideways) and 30 deg/s. A body-frame velocity turning at w is a
    setpoint rotating at w for PX4's PI velocity loop, which flies it at |G(jw)| = 1.077 times
    its speed (5.38 m/s) on a circle of that speed / w (10.3 m): speed to 0.1 m/s, turn rate to
    3 deg/s, radius (from three positions flown) to 3 %."""
    with drone_on(simulated_vehicles, vehicle_base_port) as (drone, _):
        drone.wait_for_global_position()
        drone.action.arm()
        drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        drone.offboard.start()

        def turn_rate_deg():
            return math.degrees(drone.telemetry.attitude_angular_velocity_body().yaw_rad_s)

        drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, -1.0, 60.0))
        drone.sleep(5)
        _, velocity = drone.ned()
        assert velocity[2] == pytest.approx(-1.0, abs=0.15) and turn_rate_deg() == pytest.approx(60.0, abs=5.0)
        drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, -60.0))
        drone.sleep(5)
        assert turn_rate_deg() == pytest.approx(-60.0, abs=5.0)
        drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        drone.sleep(2)
        for forward, right in ((5.0, 0.0), (0.0, -5.0)):
            drone.offboard.set_velocity_body(VelocityBodyYawspeed(forward, right, 0.0, 30.0))
            drone.sleep(6)  # of the example's 15: the turn has settled
            track = []
            for _ in range(12):
                track.append(drone.ned()[0][:2])
                drone.sleep(0.75)
            _, velocity = drone.ned()
            w = math.radians(30.0)
            speed = 5.0 * abs(HORIZONTAL_LOOP.freqresp([w])[1][0])
            assert np.hypot(*velocity[:2]) == pytest.approx(speed, abs=0.1)
            assert turn_rate_deg() == pytest.approx(30.0, abs=3.0)
            track = np.array(track)  # 9 s of a 12 s circle: its radius from three points
            a, b, c = track[0], track[len(track) // 2], track[-1]
            area = 0.5 * abs((b[0] - a[0]) * (c[1] - a[1]) - (b[1] - a[1]) * (c[0] - a[0]))
            radius = np.linalg.norm(b - a) * np.linalg.norm(c - b) * np.linalg.norm(a - c) / (4.0 * area)
            assert radius == pytest.approx(speed / w, rel=0.03)
            drone.offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
            drone.sleep(5)
            assert np.linalg.norm(drone.ned()[1]) < 0.3
        drone.offboard.stop()


@pytest.mark.slow
def test_mavsdk_example_offboard_attitude(simulated_vehicles, vehicle_base_port):
    """examples/offboard_attitude.py: roll +-30 deg at 60 % thrust. The roll is tracked (3 deg)
    and does what it must: 60 % of the maximum thrust (19 N) lifts 0.775 kg (0.4 hovers), a
    right roll accelerates east while facing north, a left roll west."""
    with drone_on(simulated_vehicles, vehicle_base_port) as (drone, _):
        drone.wait_for_global_position()
        drone.action.arm()
        drone.offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
        drone.offboard.start()
        east_speeds = []
        for roll in (30.0, -30.0, 0.0):
            drone.offboard.set_attitude(Attitude(roll, 0.0, 0.0, 0.6))
            drone.sleep(2)
            assert drone.telemetry.attitude_euler().roll_deg == pytest.approx(roll, abs=3.0)
            east_speeds.append(drone.ned()[1][1])
        assert east_speeds[0] > 5.0 and east_speeds[1] < east_speeds[0] - 5.0  # ~ +-g tan 30 = 5.7 m/s^2
        assert drone.ned()[1][2] < -5.0  # climbing
        drone.offboard.stop()
        wait_for(lambda: drone.telemetry.flight_mode() == FlightMode.HOLD, 3, "HOLD")
        drone.sleep(10)
        # HOLD brakes and returns to where it began, at PX4's speed limits (MPC_Z_VEL_MAX_DN 1.5).
        _, velocity = drone.ned()
        assert np.hypot(*velocity[:2]) < 0.2 and 0.0 < velocity[2] <= 1.5 + 0.05


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_example_takeoff_and_land(simulated_vehicles, vehicle_base_port, autopilot):
    """examples/takeoff_and_land.py: up to the default takeoff altitude (PX4 MIS_TAKEOFF_ALT
    2.5 m, MAVSDK's for ArduPilot), down, and disarmed, with the autopilot's status texts."""
    with drone_on(simulated_vehicles, vehicle_base_port, autopilot) as (drone, _):
        drone.wait_for_global_position()
        drone.action.arm()
        drone.action.takeoff()
        drone.sleep(10)
        altitude = drone.telemetry.position().relative_altitude_m
        assert altitude == pytest.approx(drone.action.get_takeoff_altitude(), abs=0.2)
        assert drone.telemetry.in_air()
        drone.action.land()
        wait_for(lambda: not drone.telemetry.in_air(), 30 / SPEEDUP + 5, "on the ground")
        wait_for(lambda: not drone.telemetry.armed(), 10, "disarmed after landing")
        assert "Landing detected" in drone.status_texts


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_example_mission_is_refused_clearly(simulated_vehicles, vehicle_base_port, autopilot):
    """examples/mission.py: missions are not simulated, so the upload fails at once with
    MAVSDK's UNSUPPORTED (the vehicle's MISSION_ACK) and a status text says why, and starting
    a mission is refused; the vehicle stays landed and disarmed."""
    items = [MissionItem(47.398039859999997, 8.5455725400000002, 25, 10, True, math.nan, math.nan,
                         MissionItem.CameraAction.NONE, math.nan, math.nan, math.nan, math.nan, math.nan),
             MissionItem(47.398036222362471, 8.5450146439425509, 25, 10, True, math.nan, math.nan,
                         MissionItem.CameraAction.NONE, math.nan, math.nan, math.nan, math.nan, math.nan)]
    with drone_on(simulated_vehicles, vehicle_base_port, autopilot) as (drone, thread):
        drone.mission.set_return_to_launch_after_mission(True)
        started = time.monotonic()
        with pytest.raises(MissionError) as refused:
            drone.mission.upload_mission(MissionPlan(items))
        assert refused.value.result == MissionResult.UNSUPPORTED and time.monotonic() - started < 2.0
        wait_for(lambda: any("missions not simulated" in text for text in drone.status_texts), 3, "the reason")
        drone.wait_for_global_position()
        drone.action.arm()
        with pytest.raises(MissionError):
            drone.mission.start_mission()
        assert not drone.telemetry.in_air()
        assert thread.vehicles.vehicles.stats[0]["mission uploads refused"] == 1


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_mavsdk_geofence_upload_and_a_breach_takes_the_fence_action(simulated_vehicles, vehicle_base_port, autopilot):
    """examples/geofence.py: an inclusion square 0.0001 deg about home (22.2 m north-south,
    15.0 m east-west here) uploaded with MAVSDK's Geofence plugin and downloaded back the same.
    Flown east out of it in offboard, the vehicle takes its fence action -- PX4 GF_ACTION 2 (its
    default): Hold; ArduCopter FENCE_ENABLE 1, FENCE_ACTION 4: Brake -- says so, and holds
    short of its offboard target: within the distance it takes to stop from the speed it crossed
    at (at most 12 m/s, MPC_XY_VEL_MAX, braking at g tan 45 deg: 7.3 m) plus the check period's
    travel (PX4 0.2 s: 2.4 m) past the edge at 7.5 m."""
    px4 = autopilot == "px4"
    parameters = {} if px4 else {"FENCE_ENABLE": 1, "FENCE_ACTION": 4}
    with drone_on(simulated_vehicles, vehicle_base_port, autopilot, parameters=parameters) as (drone, thread):
        drone.wait_for_global_position()
        home = drone.telemetry.home()
        lat, lon = home.latitude_deg, home.longitude_deg
        corners = [(lat + south_north * 1e-4, lon + west_east * 1e-4)
                   for south_north, west_east in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        geofence = Geofence(drone.system)
        geofence.upload_geofence(GeofenceData([Polygon([Point(*c) for c in corners], FenceType.INCLUSION)], []))
        (polygon,) = geofence.download_geofence().polygons
        assert polygon.fence_type == FenceType.INCLUSION
        np.testing.assert_allclose([(p.latitude_deg, p.longitude_deg) for p in polygon.points], corners, atol=1e-7)
        assert thread.vehicles.summary()["vehicles"][0]["fence_items"] == 4
        retry(drone.action.arm)
        retry(drone.action.takeoff)
        wait_for(lambda: -drone.ned()[0][2] > 1.8, 20 / SPEEDUP + 5, "takeoff")  # MAVSDK: 2 m for ArduPilot
        position, _ = drone.ned()
        drone.offboard.set_position_ned(PositionNedYaw(*position, 0.0))
        retry(drone.offboard.start)
        wait_for(lambda: drone.telemetry.flight_mode() == FlightMode.OFFBOARD, 5, "OFFBOARD")
        drone.offboard.set_position_ned(PositionNedYaw(0.0, 25.0, position[2], 0.0))
        wait_for(lambda: drone.telemetry.flight_mode() != FlightMode.OFFBOARD, 10 / SPEEDUP + 3, "the fence action")
        drone.sleep(8)
        stopped, velocity = drone.ned()
        assert 7.5 < stopped[1] < 7.5 + 7.3 + 2.4 and np.linalg.norm(velocity) < 0.2, (stopped, velocity)
        drone.sleep(2)
        assert np.linalg.norm(drone.ned()[0] - stopped) < 0.1  # holding, not flying on to the target
        said = "Geofence: approaching or outside geofence" if px4 else "Polygon fence breached"
        wait_for(lambda: said in drone.status_texts, 3, said)
        assert (drone.telemetry.flight_mode() == FlightMode.HOLD) if px4 else thread.vehicles.commander_rows()[
            0, C.C_MODE_VARIANT] == COPTER_MODES["BRAKE"]
        assert thread.vehicles.summary()["vehicles"][0]["fence_breaches"] == 1
        retry(drone.action.land)
        wait_for(lambda: not drone.telemetry.in_air(), 30 / SPEEDUP + 5, "on the ground")


def mavproxy():
    return pathlib.Path(sys.executable).with_name("mavproxy.py")


@pytest.mark.slow
def test_mavproxy_shows_the_mode_and_the_position(simulated_vehicles, vehicle_base_port, tmp_path):
    base = vehicle_base_port
    gcs_port = base + 10
    # At real time: the takeoff (2.5 m at 1.5 m/s) outlasts a 1 Hz heartbeat, so the prompt shows it.
    simulated_vehicles(1, layout=PortLayout(base, gcs_port), speedup=1.0)
    # MAVProxy drives the vehicle over the ground-station link itself (one-shot --cmd commands run
    # before the vehicle is known, so they are repeated).
    commands = "repeat add 1 arm throttle; repeat add 1 takeoff 5; repeat add 1 status GLOBAL_POSITION_INT"
    result = subprocess.run(
        ["timeout", "14", str(mavproxy()), f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive",
         f"--state-basedir={tmp_path}", f"--cmd={commands}"],
        capture_output=True, text=True, env=dict(os.environ, HOME=str(tmp_path)), cwd=tmp_path)
    out = result.stdout
    assert "Detected vehicle 1:1" in out and "Received 25 parameters" in out, out[-3000:]
    assert "Mode LOITER" in out and "ARMED" in out and "TAKEOFF>" in out, out[-3000:]  # the prompt shows the mode
    heights = [int(line.split("relative_alt : ")[1].split(",")[0]) for line in out.splitlines()
               if "GLOBAL_POSITION_INT" in line and "relative_alt" in line]
    assert heights and max(heights) > 2000  # mm: MAVProxy saw it climb


def signed_ground_station(vehicle_port, key):
    link = open_udp_link(remote=("127.0.0.1", vehicle_port), system_id=255, component_id=190,
                         signing=None if key is None else LinkSigning(key))
    return link


def acks(link, command, timeout=1.0):
    found = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        select.select([link.sock], [], [], 0.05)
        found += [m for m, _ in link.receive() if m.get_type() == "COMMAND_ACK" and m.command == command]
    return found


def test_a_signed_vehicle_obeys_signed_commands_only(simulated_vehicles, vehicle_base_port):
    base = vehicle_base_port
    thread = simulated_vehicles(1, layout=PortLayout(base, 0), signing=LinkSigning(KEY))
    vehicle_port = PortLayout(base, 0).api_local(0)
    arm = mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    time.sleep(1.2)  # the simulated position estimate becomes valid after 1 s
    unsigned, wrong, signed = (signed_ground_station(vehicle_port, key) for key in (None, bytes(32), KEY))
    try:
        for link in (unsigned, wrong):
            link.send(arm)
            assert acks(link, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5) == []
        frame = arm.pack(signed.mav)  # a signed frame, sent twice: the copy is a replay
        signed.sock.sendto(frame, ("127.0.0.1", vehicle_port))
        (ack,) = acks(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and ack.get_signed()
        signed.sock.sendto(frame, ("127.0.0.1", vehicle_port))
        assert acks(signed, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5) == []
        counters = thread.vehicles.links[0][0].counters
        assert counters.unsigned_rejected >= 1 and counters.bad_signature >= 1 and counters.replayed == 1
        assert thread.vehicles.vehicles.stats[0]["in COMMAND_LONG"] == 1  # only the signed one got through
        # Its telemetry is signed: a ground station with the key hears it.
        link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}"), signing=LinkSigning(KEY))
        try:
            assert link.wait_until(lambda: 1 in link.vehicles and link.vehicles[1].armed, 3.0)
            assert link.links[0].counters.signed_accepted > 0 and link.links[0].counters.unsigned_rejected == 0
        finally:
            link.close()
    finally:
        for link in (unsigned, wrong, signed):
            link.close()


@pytest.mark.slow
def test_px4_holds_when_its_offboard_stream_stops(simulated_vehicles, vehicle_base_port):
    base = vehicle_base_port
    thread = simulated_vehicles(1, layout=PortLayout(base, 0), speedup=2.0)
    link = SwarmLink(parse_udp_endpoints(f"udpin:127.0.0.1:{base}"))
    try:
        session = Session(link, 1, np.array([[0.0, 0.0, 2.5]]), 0.0, np.zeros((0, 3)), 0.6, 0.225)
        for step in ("discover", "preflight", "assign", "arm", "takeoff", "offboard"):
            session.run_step(step, getattr(session, step))
        record = link.vehicles[1]
        assert record.mode == "OFFBOARD"
        link.stop_keepalive()  # drake-vrb "dies": no more targets
        stopped = link.reported_time(1)
        assert link.wait_until(lambda: "offboard signal lost" in record.last_text(), 5.0)
        # After COM_OF_LOSS_T (1 s of the vehicle's clock) from the last target, not before.
        waited = link.reported_time(1) - stopped
        assert 0.8 <= waited < 1.5, waited
        assert link.wait_until(lambda: record.mode == "AUTO.LOITER", 3.0)  # heartbeats are 1 Hz
        height = link.world_state(1)[2]
        link.wait_until(lambda: False, 1.0)
        assert abs(link.world_state(1)[2] - height) < 0.1 and record.armed
        assert thread.vehicles.summary()["vehicles"][0]["failsafes"] == 1
        session.run_step("land", session.land)
    finally:
        link.close()


@pytest.mark.slow
def test_a_vehicle_in_wind_and_gnss_reports_its_estimate(simulated_vehicles, vehicle_base_port):
    """``--environment outdoor_gps``: MAVSDK holds a PX4 vehicle at a position; the telemetry
    (the estimate, as a real autopilot reports it) stays at the setpoint, while the airframe
    itself is off it by the GNSS error (decimetres) and the gusts move it."""
    base = vehicle_base_port
    environment = vehicle_environment("outdoor_gps", QuadrotorParams(), VEHICLE_PERIOD, 1, seed=2)
    thread = simulated_vehicles(1, "px4", layout=PortLayout(base, 0), speedup=3.0, environment=environment)
    with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as sdk:
        sdk.add_any_connection(f"udpin://127.0.0.1:{base}")
        system = sdk.first_autopilot(timeout_s=10.0)
        telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
        wait_for(telemetry.health_all_ok, 10, "health_all_ok")
        action.set_takeoff_altitude(3.0)
        retry(action.arm)
        retry(action.takeoff)
        wait_for(lambda: -telemetry.position_velocity_ned().position.down_m > 2.7, 15, "takeoff to 3 m")
        offboard.set_position_ned(PositionNedYaw(1.0, 0.0, -3.0, 0.0))
        time.sleep(1.2 / 3.0 + 0.3)
        retry(offboard.start)
        time.sleep(8.0 / 3.0)  # 8 s of the vehicle's clock holding the setpoint
        reported = []
        for _ in range(20):
            p = telemetry.position_velocity_ned().position
            reported.append((p.east_m, p.north_m, -p.down_m))  # world ENU, the spawn at the origin
            time.sleep(0.05)
        t, states = thread.vehicles.true_states()
    hold = t > t[-1] - 2.0
    true = states[hold, 0, :3]
    np.testing.assert_allclose(np.mean(reported, axis=0), [0.0, 1.0, 3.0], atol=0.3)
    offset = np.linalg.norm(true.mean(axis=0) - np.mean(reported, axis=0))
    assert 0.02 < offset < 1.0  # the GNSS drift (0.1 m horizontally, 0.15 m vertically per axis)
    assert np.std(states[hold, 0, 6:8]) > 0.01  # m/s: the gusts (0.6 m/s) keep it moving
