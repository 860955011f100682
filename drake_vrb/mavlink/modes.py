"""Flight modes as PX4 and ArduPilot encode them, and the type_mask of position targets.

HEARTBEAT carries ``base_mode`` (MAV_MODE_FLAG bits) and ``custom_mode`` (the autopilot's own
mode number); ground stations show the mode by decoding ``custom_mode`` for the autopilot named
in ``HEARTBEAT.autopilot``:

* PX4 (MAV_AUTOPILOT_PX4 = 12): ``custom_mode = main << 16 | sub << 24`` (px4_custom_mode.h):
  OFFBOARD is main mode 6; Hold, Takeoff, Land and Return are sub modes 3, 2, 6, 5 of AUTO (4).
  MAV_CMD_DO_SET_MODE takes ``param1 = base_mode`` (with CUSTOM_MODE_ENABLED), ``param2 =
  main``, ``param3 = sub``.
* ArduCopter (MAV_AUTOPILOT_ARDUPILOTMEGA = 3): ``custom_mode`` is the Copter mode number
  (GUIDED 4, LOITER 5, RTL 6, LAND 9, BRAKE 17, ...); DO_SET_MODE takes it in ``param2``.

SET_POSITION_TARGET_LOCAL_NED ``type_mask``: a set bit means "ignore this field"
(POSITION_TARGET_TYPEMASK). drake-vrb streams position, velocity, acceleration and yaw:
:data:`MASK_POSITION_VELOCITY_ACCELERATION_YAW` = 2048 (only the yaw rate ignored).
"""

import numpy as np

# MAV_AUTOPILOT
AUTOPILOT_ARDUPILOTMEGA = 3
AUTOPILOT_PX4 = 12

# MAV_MODE_FLAG
MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MODE_FLAG_TEST_ENABLED = 2
MODE_FLAG_AUTO_ENABLED = 4
MODE_FLAG_GUIDED_ENABLED = 8
MODE_FLAG_STABILIZE_ENABLED = 16
MODE_FLAG_HIL_ENABLED = 32
MODE_FLAG_MANUAL_INPUT_ENABLED = 64
MODE_FLAG_SAFETY_ARMED = 128

# PX4 main modes and AUTO sub modes (px4_custom_mode.h).
PX4_MAIN_MODES = {"MANUAL": 1, "ALTCTL": 2, "POSCTL": 3, "AUTO": 4, "ACRO": 5, "OFFBOARD": 6,
                  "STABILIZED": 7, "RATTITUDE": 8}
PX4_AUTO_SUB_MODES = {"READY": 1, "TAKEOFF": 2, "LOITER": 3, "MISSION": 4, "RTL": 5, "LAND": 6,
                      "FOLLOW_TARGET": 8, "PRECLAND": 9}
PX4_MAIN_OFFBOARD = PX4_MAIN_MODES["OFFBOARD"]
PX4_MAIN_AUTO = PX4_MAIN_MODES["AUTO"]

# ArduCopter mode numbers (ArduCopter/mode.h).
COPTER_MODES = {"STABILIZE": 0, "ACRO": 1, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5,
                "RTL": 6, "CIRCLE": 7, "LAND": 9, "DRIFT": 11, "SPORT": 13, "FLIP": 14,
                "AUTOTUNE": 15, "POSHOLD": 16, "BRAKE": 17, "THROW": 18, "SMART_RTL": 21}
COPTER_GUIDED = COPTER_MODES["GUIDED"]
COPTER_LAND = COPTER_MODES["LAND"]


def px4_custom_mode(main, sub=0):
    """PX4's HEARTBEAT.custom_mode of main mode ``main`` and sub mode ``sub``."""
    return (int(main) << 16) | (int(sub) << 24)


def px4_mode_parts(custom_mode):
    """``(main, sub)`` of a PX4 custom_mode."""
    custom_mode = int(custom_mode)
    return (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF


def px4_mode_name(custom_mode):
    """PX4 mode as ground stations show it (``OFFBOARD``, ``AUTO.LOITER``, ...)."""
    main, sub = px4_mode_parts(custom_mode)
    main_name = {v: k for k, v in PX4_MAIN_MODES.items()}.get(main, f"MAIN{main}")
    if main == PX4_MAIN_AUTO:
        return f"AUTO.{ {v: k for k, v in PX4_AUTO_SUB_MODES.items()}.get(sub, f'SUB{sub}') }"
    return main_name


def copter_mode_name(custom_mode):
    """ArduCopter mode name of a custom_mode number."""
    return {v: k for k, v in COPTER_MODES.items()}.get(int(custom_mode), f"MODE{int(custom_mode)}")


def mode_name(autopilot, custom_mode):
    """The mode of a HEARTBEAT as text, for the autopilot that sent it."""
    if autopilot == AUTOPILOT_PX4:
        return px4_mode_name(custom_mode)
    if autopilot == AUTOPILOT_ARDUPILOTMEGA:
        return copter_mode_name(custom_mode)
    return f"custom mode {int(custom_mode)}"


def is_offboard(autopilot, custom_mode):
    """True if a HEARTBEAT's mode accepts streamed setpoints: PX4 OFFBOARD, ArduCopter GUIDED."""
    if autopilot == AUTOPILOT_PX4:
        return px4_mode_parts(custom_mode)[0] == PX4_MAIN_OFFBOARD
    return autopilot == AUTOPILOT_ARDUPILOTMEGA and int(custom_mode) == COPTER_GUIDED


def offboard_mode_command(autopilot):
    """``(param1, param2, param3)`` of MAV_CMD_DO_SET_MODE that enters PX4 OFFBOARD or
    ArduCopter GUIDED (armed flag not set: the autopilots take the arming state from
    MAV_CMD_COMPONENT_ARM_DISARM only)."""
    if autopilot == AUTOPILOT_PX4:
        return float(MODE_FLAG_CUSTOM_MODE_ENABLED), float(PX4_MAIN_OFFBOARD), 0.0
    return float(MODE_FLAG_CUSTOM_MODE_ENABLED), float(COPTER_GUIDED), 0.0


# POSITION_TARGET_TYPEMASK: bit set = field ignored.
IGNORE_X, IGNORE_Y, IGNORE_Z = 1, 2, 4
IGNORE_VX, IGNORE_VY, IGNORE_VZ = 8, 16, 32
IGNORE_AX, IGNORE_AY, IGNORE_AZ = 64, 128, 256
FORCE_SETPOINT = 512  # afx..afz are a force, not an acceleration
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ

# Masks clients send (MAVSDK's offboard plugin, ArduPilot's docs) and drake-vrb's own stream.
MASK_POSITION_YAW = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW_RATE  # 2552
MASK_VELOCITY_YAW = IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW_RATE  # 2503
MASK_POSITION_VELOCITY_YAW = IGNORE_ACCELERATION | IGNORE_YAW_RATE  # 2496
MASK_ACCELERATION = IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW | IGNORE_YAW_RATE  # 3135
MASK_POSITION_VELOCITY_ACCELERATION_YAW = IGNORE_YAW_RATE  # 2048, drake-vrb's stream

# MAV_FRAME values a local position target may use.
FRAME_LOCAL_NED = 1
FRAME_LOCAL_OFFSET_NED = 7
FRAME_BODY_NED = 8
FRAME_BODY_OFFSET_NED = 9
LOCAL_FRAMES = (FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED)


def masked_target(type_mask, position, velocity, acceleration, yaw, yaw_rate):
    """The fields of a position target with every ignored field set to NaN (PX4's convention
    for "not controlled"), per axis.

    Returns ``(position (3,), velocity (3,), acceleration (3,), yaw, yaw_rate)`` as floats; a
    FORCE_SETPOINT target has its acceleration NaN (forces are not accelerations).
    """
    mask = int(type_mask)

    def pick(values, bits):
        return np.array([np.nan if mask & bit else float(v) for v, bit in zip(values, bits)])

    p = pick(position, (IGNORE_X, IGNORE_Y, IGNORE_Z))
    v = pick(velocity, (IGNORE_VX, IGNORE_VY, IGNORE_VZ))
    a = np.full(3, np.nan) if mask & FORCE_SETPOINT else pick(acceleration, (IGNORE_AX, IGNORE_AY, IGNORE_AZ))
    return (p, v, a, np.nan if mask & IGNORE_YAW else float(yaw),
            np.nan if mask & IGNORE_YAW_RATE else float(yaw_rate))
