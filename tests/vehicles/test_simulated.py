"""The simulated vehicles as third-party ground stations see them: MAVSDK flies one through its
public API, MAVProxy shows its mode and position, a signed link obeys only signed commands, and
PX4's stream-loss failsafe holds a vehicle whose offboard stream stops."""

import math
import os
import pathlib
import select
import subprocess
import sys
import time

import numpy as np
import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionError
from mavsdk.plugins.offboard import Offboard, OffboardError, PositionNedYaw, VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import open_udp_link, parse_udp_endpoints
from drake_vrb.mavlink.link_signing import LinkSigning
from drake_vrb.quadrotor.params import QuadrotorParams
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
        # PX4 wants a stream before OFFBOARD: MAVSDK repeats the last setpoint at 20 Hz.
        offboard.set_position_ned(PositionNedYaw(position.north_m, position.east_m, position.down_m, 0.0))
        time.sleep(1.2 / 3.0 + 0.3)
        retry(offboard.start)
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


def mavproxy():
    return pathlib.Path(sys.executable).with_name("mavproxy.py")


@pytest.mark.slow
def test_mavproxy_shows_the_mode_and_the_position(simulated_vehicles, vehicle_base_port, tmp_path):
    base = vehicle_base_port
    gcs_port = base + 10
    simulated_vehicles(1, layout=PortLayout(base, gcs_port), speedup=2.0)
    # MAVProxy drives the vehicle over the ground-station link itself (one-shot --cmd commands run
    # before the vehicle is known, so they are repeated).
    commands = "repeat add 1 arm throttle; repeat add 1 takeoff 5; repeat add 1 status GLOBAL_POSITION_INT"
    result = subprocess.run(
        ["timeout", "14", str(mavproxy()), f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive",
         f"--state-basedir={tmp_path}", f"--cmd={commands}"],
        capture_output=True, text=True, env=dict(os.environ, HOME=str(tmp_path)), cwd=tmp_path)
    out = result.stdout
    assert "Detected vehicle 1:1" in out and "Received 22 parameters" in out, out[-3000:]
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
