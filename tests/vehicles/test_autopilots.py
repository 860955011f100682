"""The autopilot flavours at the message level: every COMMAND_LONG answered, parameters encoded as
PX4 (bytewise) and ArduPilot (C cast) do, modes, takeoff altitudes, target frames and masks,
attitude targets, mission and rally uploads refused with a MISSION_ACK, telemetry before and after
the position estimate is valid."""

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.math.rotations import rotation_from_rpy
from drake_vrb.mavlink import frames, modes
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.autopilots import ArduPilot, Px4
from drake_vrb.vehicles.mission_transfer import Transfer
from drake_vrb.vehicles.telemetry import Streams, VehicleView

REFERENCE = (47.397742, 8.545594, 488.0)
ORIGIN = np.array([0.0, 2.0, 0.0])  # vehicle 2's spawn point, world ENU


def wire(message, source=(255, 190)):
    """``message`` as a receiver sees it: packed by a ground station and parsed."""
    buffer = message.pack(mavlink.MAVLink(None, *source))
    return mavlink.MAVLink(None, 1, 1).parse_buffer(buffer)[0]


def vehicle(autopilot, t=5.0, airframe=None):
    rows = C.initial_state(ORIGIN[None], [0.5 * np.pi])
    rows[:, C.C_MODE_VARIANT] = autopilot.initial_mode_variant()
    values = autopilot.table.defaults([2])
    state = np.zeros(12) if airframe is None else airframe
    if airframe is None:
        state[:3], state[5] = ORIGIN, 0.5 * np.pi
    return VehicleView(0, 2, rows[0], values[0], autopilot.settings(values)[0], state, t, ORIGIN, REFERENCE,
                       transfer=Transfer())


def command(view, autopilot, number, *params, target=2):
    params = list(params) + [0.0] * (7 - len(params))
    replies = autopilot.handle(view, wire(mavlink.MAVLink_command_long_message(target, 1, number, 0, *params)),
                               Streams())
    acks = [r for r in replies if r.get_type() == "COMMAND_ACK"]
    return replies, acks


@pytest.mark.parametrize("autopilot", [Px4(), ArduPilot()], ids=["px4", "ardupilot"])
def test_every_command_long_gets_one_ack_addressed_to_the_sender(autopilot):
    view = vehicle(autopilot)
    cases = [(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1.0], mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20000.0],
              mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, [mavlink.MAVLINK_MSG_ID_SCALED_IMU, 20000.0],
              mavlink.MAV_RESULT_UNSUPPORTED),
             (mavlink.MAV_CMD_REQUEST_MESSAGE, [mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION], mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_REQUEST_MESSAGE, [mavlink.MAVLINK_MSG_ID_HOME_POSITION], mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_DO_SET_MODE, [1.0, 99.0, 0.0], mavlink.MAV_RESULT_UNSUPPORTED),
             (mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, [1.0], mavlink.MAV_RESULT_UNSUPPORTED),
             (mavlink.MAV_CMD_NAV_LAND, [0.0], mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [0.0], mavlink.MAV_RESULT_ACCEPTED),
             (mavlink.MAV_CMD_NAV_TAKEOFF, [0.0] * 6 + [5.0], mavlink.MAV_RESULT_DENIED)]  # disarmed
    for number, params, result in cases:
        replies, acks = command(view, autopilot, number, *params)
        assert len(acks) == 1, number
        ack = acks[0]
        assert (ack.command, ack.result, ack.target_system, ack.target_component) == (number, result, 255, 190)
    replies, _ = command(view, autopilot, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert replies[1].get_type() == "AUTOPILOT_VERSION"
    assert replies[1].capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0, target=7) == ([], [])
    # A denial says why (ArduCopter cannot arm in LAND, where the land command left it).
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert (ack.result == mavlink.MAV_RESULT_DENIED) == isinstance(autopilot, ArduPilot)
    command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    view.row[C.C_MODE] = C.Mode.HOLD
    view.row[C.C_LANDED] = C.Landed.IN_AIR
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and view.events[-1][1] == "Arming denied: not landed"


def test_px4_parameters_are_bytewise_and_change_the_vehicle():
    autopilot, view = Px4(), None
    view = vehicle(autopilot)
    replies = autopilot.handle(view, wire(mavlink.MAVLink_param_request_list_message(2, 1)), Streams())
    assert len(replies) == len(autopilot.table.spec) and {r.param_count for r in replies} == {len(replies)}
    by_name = {r.param_id: r for r in replies}
    assert by_name["MAV_SYS_ID"].param_type == mavlink.MAV_PARAM_TYPE_INT32
    assert struct.unpack("<i", struct.pack("<f", by_name["MAV_SYS_ID"].param_value))[0] == 2  # bytewise
    assert by_name["COM_OF_LOSS_T"].param_value == pytest.approx(1.0)
    land = struct.unpack("<f", struct.pack("<i", 4))[0]
    (echo,) = autopilot.handle(view, wire(mavlink.MAVLink_param_set_message(
        2, 1, b"COM_OBL_RC_ACT", land, mavlink.MAV_PARAM_TYPE_INT32)), Streams())
    assert echo.param_id == "COM_OBL_RC_ACT" and echo.param_value == land
    assert view.settings[C.S_LOSS_ACTION] == C.LossAction.LAND
    # A float where PX4 keeps an integer (or an unknown name) gets no echo.
    assert autopilot.handle(view, wire(mavlink.MAVLink_param_set_message(
        2, 1, b"COM_OBL_RC_ACT", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)), Streams()) == []
    assert autopilot.handle(view, wire(mavlink.MAVLink_param_set_message(
        2, 1, b"NO_SUCH_PARAM", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)), Streams()) == []
    (read,) = autopilot.handle(view, wire(mavlink.MAVLink_param_request_read_message(2, 1, b"MIS_TAKEOFF_ALT", -1)),
                               Streams())
    assert read.param_value == pytest.approx(2.5)


def test_ardupilot_parameters_are_c_cast():
    autopilot = ArduPilot()
    view = vehicle(autopilot)
    (value,) = autopilot.handle(view, wire(mavlink.MAVLink_param_request_read_message(2, 1, b"SYSID_THISMAV", -1)),
                                Streams())
    assert value.param_value == 2.0 and value.param_type == mavlink.MAV_PARAM_TYPE_INT32
    autopilot.handle(view, wire(mavlink.MAVLink_param_set_message(2, 1, b"GUID_TIMEOUT", 0.5,
                                                                  mavlink.MAV_PARAM_TYPE_REAL32)), Streams())
    assert view.settings[C.S_VELOCITY_TIMEOUT] == 0.5


def test_px4_modes_heartbeat_and_takeoff_altitude():
    autopilot = Px4()
    view = vehicle(autopilot)
    heartbeat = autopilot.make(mavlink.MAVLINK_MSG_ID_HEARTBEAT, view)
    assert heartbeat.autopilot == modes.AUTOPILOT_PX4 and heartbeat.type == mavlink.MAV_TYPE_QUADROTOR
    assert heartbeat.custom_mode == modes.px4_custom_mode(4, 3) and not heartbeat.base_mode & 128
    # OFFBOARD without a stream: selectable while disarmed, but not armable; armed, denied.
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and view.events[-1][1] == "Arming denied: no offboard signal"
    command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0)  # AUTO.LOITER
    command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert view.events[-1][1] == "Switching to Offboard is currently not available"
    # One target is a live stream (PX4's offboardCheck: younger than COM_OF_LOSS_T).
    autopilot.handle(view, target_message(modes.MASK_POSITION_YAW), Streams())
    view.t += 0.9 * view.settings[C.S_LOSS_TIMEOUT]
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and view.row[C.C_MODE] == C.Mode.OFFBOARD
    command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0, 3.0)
    # Takeoff to 492 m AMSL = 4 m above home (488 m); 489 m is raised to MIS_TAKEOFF_ALT.
    command(view, autopilot, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 492.0)
    assert view.row[C.C_TAKEOFF_Z] == pytest.approx(4.0, abs=1e-6) and view.row[C.C_MODE] == C.Mode.TAKEOFF
    command(view, autopilot, mavlink.MAV_CMD_NAV_TAKEOFF, *([math.nan] * 6), 489.0)
    assert view.row[C.C_TAKEOFF_Z] == pytest.approx(2.5, abs=1e-6)
    assert view.events[-1][1] == "Using minimum takeoff altitude: 2.50 m"
    heartbeat = autopilot.make(mavlink.MAVLINK_MSG_ID_HEARTBEAT, view)
    assert heartbeat.custom_mode == modes.px4_custom_mode(4, 2) and heartbeat.base_mode & 128


def test_ardupilot_takeoff_needs_guided_and_brake_is_shown_as_asked():
    autopilot = ArduPilot()
    view = vehicle(autopilot)
    command(view, autopilot, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_NAV_TAKEOFF, *([0.0] * 6), 3.0)
    assert ack.result == mavlink.MAV_RESULT_DENIED and "GUIDED" in view.events[-1][1]
    command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0)
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_NAV_TAKEOFF, *([0.0] * 6), 3.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED and view.row[C.C_TAKEOFF_Z] == 3.0
    assert autopilot.make(mavlink.MAVLINK_MSG_ID_HEARTBEAT, view).custom_mode == 4  # GUIDED while climbing
    command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 17.0)
    assert autopilot.make(mavlink.MAVLINK_MSG_ID_HEARTBEAT, view).custom_mode == 17  # BRAKE, not LOITER


def target_message(mask, frame=modes.FRAME_LOCAL_NED, p=(1.0, 2.0, -3.0), v=(0.5, 0.0, 0.0), a=(0.0, 0.1, 0.0),
                   yaw=0.2, target=2):
    return wire(mavlink.MAVLink_set_position_target_local_ned_message(0, target, 1, frame, mask, *p, *v, *a, yaw, 0.0))


def test_px4_targets_in_every_local_frame():
    autopilot = Px4()
    airframe = np.zeros(12)
    airframe[:3] = ORIGIN + [1.0, 1.0, 2.0]  # 1 m east, 1 m north, 2 m up of its origin
    airframe[5] = 0.0  # facing east: NED heading 90 deg
    view = vehicle(autopilot, airframe=airframe)
    p_ned = np.array([1.0, 2.0, -3.0])
    cases = {
        modes.FRAME_LOCAL_NED: (ORIGIN + frames.ned_to_enu(p_ned), [0.0, 0.5, 0.0]),
        modes.FRAME_LOCAL_OFFSET_NED: (airframe[:3] + frames.ned_to_enu(p_ned), [0.0, 0.5, 0.0]),
        # Body frames: forward (x) is east here, so 0.5 m/s forward is +x in ENU.
        modes.FRAME_BODY_NED: (ORIGIN + frames.ned_to_enu(p_ned), [0.5, 0.0, 0.0]),
        modes.FRAME_BODY_OFFSET_NED: (airframe[:3] + np.array([1.0, -2.0, 3.0]), [0.5, 0.0, 0.0]),
    }
    for frame, (position, velocity) in cases.items():
        autopilot.handle(view, target_message(modes.MASK_POSITION_VELOCITY_ACCELERATION_YAW, frame), Streams())
        np.testing.assert_allclose(view.row[C.C_TARGET][0:3], position, atol=1e-12, err_msg=str(frame))
        np.testing.assert_allclose(view.row[C.C_TARGET][3:6], velocity, atol=1e-12, err_msg=str(frame))
    assert view.row[C.C_TARGET][9] == pytest.approx(frames.yaw_ned_to_enu(0.2))
    assert view.stats["targets accepted"] == 4
    # Velocity only (MAVSDK's set_velocity_ned): position free.
    autopilot.handle(view, target_message(modes.MASK_VELOCITY_YAW), Streams())
    assert np.all(np.isnan(view.row[C.C_TARGET][0:3])) and np.all(np.isnan(view.row[C.C_TARGET][6:9]))
    # Refused: a global frame, nothing controlled, another vehicle's target.
    for message in (target_message(2048, frame=mavlink.MAV_FRAME_GLOBAL_INT), target_message(0xFFF),
                    target_message(2048, target=9)):
        autopilot.handle(view, message, Streams())
    assert view.stats["targets refused"] == 2 and view.stats["targets accepted"] == 5


def test_ardupilot_takes_whole_vectors_and_only_in_guided():
    autopilot = ArduPilot()
    view = vehicle(autopilot)
    autopilot.handle(view, target_message(modes.MASK_POSITION_YAW), Streams())
    assert view.stats["targets refused"] == 1  # not in GUIDED
    command(view, autopilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0)
    autopilot.handle(view, target_message(modes.IGNORE_Y | modes.IGNORE_VELOCITY | modes.IGNORE_ACCELERATION),
                     Streams())
    assert view.stats["targets refused"] == 2  # a position with one axis missing is no position
    autopilot.handle(view, target_message(modes.MASK_POSITION_VELOCITY_YAW), Streams())
    assert view.stats["targets accepted"] == 1 and np.all(np.isfinite(view.row[C.C_TARGET][0:6]))


def test_telemetry_waits_for_the_position_estimate_and_agrees_with_the_frames():
    autopilot = Px4()
    early = vehicle(autopilot, t=0.5)
    assert autopilot.make(mavlink.MAVLINK_MSG_ID_HOME_POSITION, early) is None
    assert not autopilot.make(mavlink.MAVLINK_MSG_ID_SYS_STATUS, early).onboard_control_sensors_health \
        & mavlink.MAV_SYS_STATUS_SENSOR_GPS
    airframe = np.zeros(12)
    airframe[:3], airframe[6:9], airframe[5] = ORIGIN + [3.0, 4.0, 5.0], [1.0, 0.0, 0.0], 0.5 * np.pi
    view = vehicle(autopilot, airframe=airframe)
    status = autopilot.make(mavlink.MAVLINK_MSG_ID_SYS_STATUS, view)
    assert status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    local = autopilot.make(mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, view)
    np.testing.assert_allclose([local.x, local.y, local.z, local.vx, local.vy], [4, 3, -5, 0, 1], atol=1e-6)
    position = autopilot.make(mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, view)
    home = autopilot.make(mavlink.MAVLINK_MSG_ID_HOME_POSITION, view)
    ned = frames.geodetic_to_ned(position.lat * 1e-7, position.lon * 1e-7, position.alt * 1e-3, REFERENCE)
    np.testing.assert_allclose(ned, frames.enu_to_ned(airframe[:3]), atol=0.02)  # 1e-7 deg ~ 1 cm
    assert position.relative_alt == 5000 and position.hdg == 0  # facing north
    home_ned = frames.geodetic_to_ned(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3, REFERENCE)
    np.testing.assert_allclose(home_ned, frames.enu_to_ned(ORIGIN), atol=0.02)


def attitude_message(mask, rpy_ned=(0.5, -0.2, 0.3), rates=(0.1, 0.2, 0.3), thrust=0.6, target=2):
    q = frames.quaternion_from_rpy(np.array([rpy_ned]))[0]
    return wire(mavlink.MAVLink_set_attitude_target_message(0, target, 1, mask, list(q), *rates, thrust))


def test_attitude_targets_as_px4_and_ardupilot_read_them():
    """SET_ATTITUDE_TARGET: MAVSDK's set_attitude (rates ignored) and set_attitude_rate
    (attitude ignored); the NED/FRD quaternion becomes ENU ZYX angles of the same attitude,
    FRD rates FLU rates; PX4's thrust is a fraction of the maximum, ArduCopter's a climb rate
    (0.5 hold, 1 full WPNAV_SPEED_UP)."""
    px4 = Px4()
    view = vehicle(px4)
    px4.handle(view, attitude_message(7), Streams())
    target = view.row[C.C_TARGET]
    R_ned = frames.rotation_from_quaternion(frames.quaternion_from_rpy(np.array([[0.5, -0.2, 0.3]])))
    R_enu = rotation_from_rpy(np.array([[*target[C.T_ATTITUDE], target[9]]]))
    np.testing.assert_allclose(frames.rotation_ned_to_enu(R_ned), R_enu, atol=1e-6)  # float32 on the wire
    assert target[C.T_THRUST] == pytest.approx(0.6) and np.all(np.isnan(target[0:9]))
    assert np.all(np.isnan(target[C.T_BODY_RATES])) and np.isnan(target[10])
    px4.handle(view, attitude_message(128, thrust=0.3), Streams())
    target = view.row[C.C_TARGET]
    np.testing.assert_allclose(target[C.T_BODY_RATES], [0.1, -0.2, -0.3], rtol=1e-7)
    assert np.all(np.isnan(target[C.T_ATTITUDE])) and target[C.T_THRUST] == pytest.approx(0.3)
    px4.handle(view, attitude_message(7 | 128), Streams())  # controls nothing
    px4.handle(view, attitude_message(7, target=9), Streams())  # someone else's
    assert view.stats["targets accepted"] == 2 and view.stats["targets refused"] == 1
    ardupilot = ArduPilot()
    view = vehicle(ardupilot)
    command(view, ardupilot, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 4.0)
    up, down = view.settings[C.S_MAX_CLIMB], view.settings[C.S_MAX_DESCENT]
    for thrust, climb in ((0.5, 0.0), (1.0, up), (0.25, -0.5 * down)):
        ardupilot.handle(view, attitude_message(7, thrust=thrust), Streams())
        assert view.row[C.C_TARGET][5] == pytest.approx(climb) and np.isnan(view.row[C.C_TARGET][C.T_THRUST])


@pytest.mark.parametrize("autopilot", [Px4(), ArduPilot()], ids=["px4", "ardupilot"])
def test_mission_uploads_are_refused_with_a_mission_ack(autopilot):
    """Missions and rally points are not simulated: an upload gets MISSION_ACK UNSUPPORTED at once
    (with the reason), never silence; an empty upload and a clear are what the vehicle holds.
    (Fences are taken: tests/vehicles/test_mission_transfer.py.)"""
    view = vehicle(autopilot)
    for mission_type in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_RALLY):
        (ack,) = autopilot.handle(view, wire(mavlink.MAVLink_mission_count_message(2, 1, 3, mission_type)), Streams())
        assert (ack.get_type(), ack.type, ack.mission_type) == ("MISSION_ACK", mavlink.MAV_MISSION_UNSUPPORTED,
                                                                mission_type)
        assert (ack.target_system, ack.target_component) == (255, 190)
    assert view.events[-1] == (mavlink.MAV_SEVERITY_WARNING, "Mission upload rejected: missions not simulated")
    for message in (mavlink.MAVLink_mission_count_message(2, 1, 0, 0), mavlink.MAVLink_mission_clear_all_message(2, 1)):
        (ack,) = autopilot.handle(view, wire(message), Streams())
        assert ack.type == mavlink.MAV_MISSION_ACCEPTED
    (count,) = autopilot.handle(view, wire(mavlink.MAVLink_mission_request_list_message(2, 1)), Streams())
    assert count.count == 0
    assert autopilot.handle(view, wire(mavlink.MAVLink_mission_count_message(9, 1, 3, 0)), Streams()) == []
    _, (ack,) = command(view, autopilot, mavlink.MAV_CMD_MISSION_START)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
