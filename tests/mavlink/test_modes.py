"""PX4 / ArduPilot mode encodings checked against pymavlink's own decoders (what MAVProxy
shows), and the type_mask fields."""

import math
import os

import numpy as np

from drake_vrb.mavlink import modes

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402


def heartbeat(autopilot, custom_mode, base_mode=modes.MODE_FLAG_CUSTOM_MODE_ENABLED):
    return mavutil.mavlink.MAVLink_heartbeat_message(mavutil.mavlink.MAV_TYPE_QUADROTOR, autopilot, base_mode,
                                                     custom_mode, 3, 3)


def test_px4_custom_modes_decode_as_ground_stations_show_them():
    assert modes.px4_custom_mode(6) == 393216  # OFFBOARD
    assert modes.px4_custom_mode(4, 3) == 50593792  # AUTO.LOITER (Hold)
    for main, sub, shown in ((6, 0, "OFFBOARD"), (4, 3, "LOITER"), (4, 2, "TAKEOFF"), (4, 6, "LAND"),
                             (4, 5, "RTL"), (3, 0, "POSCTL")):
        custom = modes.px4_custom_mode(main, sub)
        assert modes.px4_mode_parts(custom) == (main, sub)
        assert mavutil.mode_string_v10(heartbeat(modes.AUTOPILOT_PX4, custom)) == shown
    assert modes.mode_name(modes.AUTOPILOT_PX4, modes.px4_custom_mode(4, 3)) == "AUTO.LOITER"
    assert modes.is_offboard(modes.AUTOPILOT_PX4, 393216) and not modes.is_offboard(modes.AUTOPILOT_PX4, 50593792)


def test_copter_mode_numbers_match_pymavlink():
    for name, number in modes.COPTER_MODES.items():
        assert mavutil.mode_string_v10(heartbeat(modes.AUTOPILOT_ARDUPILOTMEGA, number)) == name
    assert modes.is_offboard(modes.AUTOPILOT_ARDUPILOTMEGA, 4)
    assert modes.offboard_mode_command(modes.AUTOPILOT_ARDUPILOTMEGA) == (1.0, 4.0, 0.0)
    assert modes.offboard_mode_command(modes.AUTOPILOT_PX4) == (1.0, 6.0, 0.0)


def test_type_masks_of_common_clients():
    # The masks MAVSDK's offboard plugin sends, and drake-vrb's own stream.
    assert (modes.MASK_POSITION_YAW, modes.MASK_VELOCITY_YAW, modes.MASK_POSITION_VELOCITY_YAW,
            modes.MASK_ACCELERATION, modes.MASK_POSITION_VELOCITY_ACCELERATION_YAW) == (2552, 2503, 2496, 3135, 2048)
    values = ((1, 2, 3), (4, 5, 6), (7, 8, 9), 0.5, 0.25)
    p, v, a, yaw, rate = modes.masked_target(modes.MASK_POSITION_VELOCITY_ACCELERATION_YAW, *values)
    np.testing.assert_array_equal(np.concatenate([p, v, a]), np.arange(1, 10))
    assert yaw == 0.5 and math.isnan(rate)
    p, v, a, yaw, rate = modes.masked_target(modes.MASK_VELOCITY_YAW, *values)
    assert np.all(np.isnan(p)) and np.all(np.isnan(a)) and list(v) == [4, 5, 6]
    # Per axis: x and z positions, y free.
    p, *_ = modes.masked_target(modes.IGNORE_Y | modes.IGNORE_VELOCITY | modes.IGNORE_ACCELERATION, *values)
    assert p[0] == 1 and math.isnan(p[1]) and p[2] == 3
    # A force setpoint is not an acceleration.
    _, _, a, _, _ = modes.masked_target(modes.FORCE_SETPOINT, *values)
    assert np.all(np.isnan(a))
