"""MAVLink as PX4 and as ArduCopter speak it, for the simulated vehicles: one message in, the
replies out, with the commander (``drake_vrb.vehicles.commander``) doing what they ask.

:class:`Px4` and :class:`ArduPilot` differ where the autopilots differ: the mode encoding
(``drake_vrb.mavlink.modes``), the parameter set and its encoding, which target fields they
require (PX4 takes each axis of SET_POSITION_TARGET_LOCAL_NED separately; ArduCopter a vector
only when all three axes are set, and only in GUIDED), the takeoff altitude (PX4: AMSL, raised
to MIS_TAKEOFF_ALT; ArduCopter: above home, in GUIDED only), the stream-loss failsafe (PX4:
COM_OF_LOSS_T then hold / land / return; ArduCopter: GUID_TIMEOUT stops velocity targets) and
which modes may be armed in.

Every COMMAND_LONG / COMMAND_INT addressed to the vehicle is answered with a COMMAND_ACK:
ACCEPTED, DENIED with a STATUSTEXT that gives the reason, or UNSUPPORTED. What each client
needs (MAVSDK's AUTOPILOT_VERSION / HOME_POSITION requests and PINGs, MAVProxy's MAVLink-FTP
probe and mission list) is answered so that they connect at once.

Targets: SET_POSITION_TARGET_LOCAL_NED (position, velocity, acceleration, yaw, yaw rate; every
local frame) and SET_ATTITUDE_TARGET (an attitude or body rates with a collective thrust; for
ArduCopter the thrust is a climb rate, 0.5 = hold, its GUIDED default). Fences are uploaded,
downloaded and cleared over the mission protocol (``drake_vrb.vehicles.mission_transfer``) and
enforced with GF_ACTION / FENCE_ACTION (``drake_vrb.vehicles.geofence``); missions are not
simulated: a mission or rally upload is answered at once with MISSION_ACK
MAV_MISSION_UNSUPPORTED and a STATUSTEXT, the vehicle reports an empty mission, and AUTO.MISSION
/ MAV_CMD_MISSION_START are refused (UNSUPPORTED).
"""

import math
import struct

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink import frames, modes
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles import parameters, targets, telemetry
from drake_vrb.vehicles.mission_transfer import ArduPilotMissions, Px4Missions

ACCEPTED, DENIED, UNSUPPORTED = mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_UNSUPPORTED
BRAKE_DECEL = 7.5  # m/s^2, ArduCopter's BRAKE_MODE_DECEL_RATE
FORCE_MAGIC = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (arm or disarm in the air)
AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
# Commands that ask for one message, and the message (REQUEST_MESSAGE names it in param1).
REQUESTED_MESSAGE = {mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                     mavlink.MAV_CMD_GET_HOME_POSITION: mavlink.MAVLINK_MSG_ID_HOME_POSITION}
_COMMON_CAPABILITIES = (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                        | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                        | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2)
# ... and what both autopilots add (each also names its parameter encoding)
_AUTOPILOT_CAPABILITIES = (_COMMON_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
                           | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                           | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
                           | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                           | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)


class Autopilot:
    """What PX4 and ArduCopter share; subclasses give the differences (class attributes and
    the ``mode_*`` / ``takeoff_altitude`` / ``accepts_target`` hooks)."""

    autopilot = 0
    table = None
    capabilities = _COMMON_CAPABILITIES
    flight_sw_version = 0
    per_axis_targets = True
    name = ""
    missions = None  # the mission protocol (and through it the geofence) of the flavour

    def settings(self, values):  # pragma: no cover - abstract
        raise NotImplementedError

    def initial_mode_variant(self):
        return 0.0

    # -- message handling ----------------------------------------------------------------
    def handle(self, view, message, streams):
        """Replies to one received message (a list; may be empty). ``streams``: the
        :class:`~drake_vrb.vehicles.telemetry.Streams` of the link it came on. Returns None
        for a message type this vehicle does not handle (the caller counts those)."""
        name = "on_" + message.get_type()
        handler = getattr(self, name, None) or getattr(self.missions, name, None)
        return None if handler is None else handler(view, message, streams)

    def for_me(self, view, target_system, target_component):
        return target_system in (0, view.system_id) and target_component in (0, AUTOPILOT_COMPONENT)

    def on_HEARTBEAT(self, view, message, streams):
        return []  # ground stations' heartbeats (GCS-loss failsafes are not simulated)

    def on_PING(self, view, message, streams):
        if message.target_system != 0:
            return []  # a reply to someone else's ping
        return [mavlink.MAVLink_ping_message(message.time_usec, message.seq, message.get_srcSystem(),
                                             message.get_srcComponent())]

    def on_TIMESYNC(self, view, message, streams):
        if message.tc1 != 0:
            return []
        return [mavlink.MAVLink_timesync_message(int(view.t * 1e9), message.ts1)]

    def on_COMMAND_LONG(self, view, message, streams):
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        params = [message.param1, message.param2, message.param3, message.param4, message.param5,
                  message.param6, message.param7]
        return self.command(view, message, message.command, params, streams)

    def on_COMMAND_INT(self, view, message, streams):
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        params = [message.param1, message.param2, message.param3, message.param4, message.x * 1e-7,
                  message.y * 1e-7, message.z]
        return self.command(view, message, message.command, params, streams)

    def on_SET_MODE(self, view, message, streams):
        if message.target_system != view.system_id:
            return []
        request = self.mode_from_set_mode(message.base_mode, message.custom_mode)
        if request is not None:
            self.apply_mode(view, *request)
        return []

    def on_PARAM_REQUEST_LIST(self, view, message, streams):
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        return [self.table.value_message(view.params, i) for i in range(len(self.table.spec))]

    def on_PARAM_REQUEST_READ(self, view, message, streams):
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        index = self._param_index(message.param_index, message.param_id)
        return [] if index is None else [self.table.value_message(view.params, index)]

    def on_PARAM_SET(self, view, message, streams):
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        index = self._param_index(-1, message.param_id)
        if index is None:
            return []  # unknown name: no echo (the autopilots stay silent too)
        value = self.table.decode(index, message.param_value, message.param_type)
        if value is None or not math.isfinite(value):
            view.events.append((mavlink.MAV_SEVERITY_WARNING,
                                f"Param {self.table.names[index]}: wrong type or value, ignored"))
            return []
        view.params[index] = value
        view.settings[:] = self.settings(view.params[None])[0]
        return [self.table.value_message(view.params, index)]  # the echo is the acknowledgement

    def _param_index(self, index, name):
        names = self.table.names
        if index >= 0:
            return index if index < len(names) else None
        name = name if isinstance(name, str) else bytes(name).split(b"\0")[0].decode(errors="replace")
        return names.index(name) if name in names else None

    def on_SET_POSITION_TARGET_LOCAL_NED(self, view, message, streams):
        return self.take_target(view, message, self.decode_target)

    def on_SET_ATTITUDE_TARGET(self, view, message, streams):
        return self.take_target(view, message, self.decode_attitude_target)

    def take_target(self, view, message, decode):
        """Store a target message's target where the autopilot takes it; counted either way."""
        if not self.for_me(view, message.target_system, message.target_component):
            return []
        target = decode(view, message)
        if target is not None and self.accepts_target(view):
            C.offboard_target(view.row, target, view.t)
            view.stats["targets accepted"] += 1
        else:
            view.stats["targets refused"] += 1
        return []

    def on_FILE_TRANSFER_PROTOCOL(self, view, message, streams):
        """No MAVLink FTP: a NAK at once (MAVProxy first asks for @PARAM/param.pck over FTP and
        falls back to PARAM_REQUEST_LIST only after ~10 s without an answer)."""
        if message.target_system not in (0, view.system_id):
            return []
        payload = bytes(message.payload)
        seq, session, opcode = struct.unpack_from("<HBB", payload)
        error = 10 if opcode == 4 else 7  # FileNotFound for OpenFileRO, else UnknownCommand
        reply = struct.pack("<HBBBBBBI", (seq + 1) & 0xFFFF, session, 129, 1, opcode, 0, 0, 0) + bytes([error])
        return [mavlink.MAVLink_file_transfer_protocol_message(0, message.get_srcSystem(), message.get_srcComponent(),
                                                               list(reply + bytes(251 - len(reply))))]

    def on_REQUEST_DATA_STREAM(self, view, message, streams):
        return []  # the legacy stream request: these vehicles stream by default

    # -- commands ---------------------------------------------------------------------------
    def ack(self, message, command, result, reason=0):
        return mavlink.MAVLink_command_ack_message(command, result, 0, reason, message.get_srcSystem(),
                                                   message.get_srcComponent())

    def decided(self, view, message, command, accepted, reason):
        if not accepted:
            view.events.append((mavlink.MAV_SEVERITY_CRITICAL, reason))
        return [self.ack(message, command, ACCEPTED if accepted else DENIED)]

    def command(self, view, message, command, p, streams):
        row, state = view.row, view.airframe
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - FORCE_MAGIC) < 0.5
            if p[0] > 0.5:
                accepted, reason = self.arm_allowed(view) if not force else (True, "")
                if accepted:
                    accepted, reason = C.arm(row, view.t, view.settings, force)
            else:
                accepted, reason = C.disarm(row, force)
            return self.decided(view, message, command, accepted, reason)
        if command == mavlink.MAV_CMD_NAV_TAKEOFF:
            altitude, reason = self.takeoff_altitude(view, p[6])
            accepted = altitude is not None
            if accepted:
                accepted, reason = C.takeoff(row, altitude, view.t, view.settings, state)
            return self.decided(view, message, command, accepted, reason)
        if command == mavlink.MAV_CMD_NAV_LAND:
            return self.decided(view, message, command, *C.land(row, state))
        if command == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            return self.decided(view, message, command, *self.apply_mode(view, C.Mode.RETURN, 0.0))
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            request = self.mode_from_command(p[0], p[1], p[2])
            if request is None:
                view.events.append((mavlink.MAV_SEVERITY_WARNING, "Mode not supported by this simulator"))
                return [self.ack(message, command, UNSUPPORTED)]
            return self.decided(view, message, command, *self.apply_mode(view, *request))
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            rate = streams.set_interval(int(p[0]), p[1])
            return [self.ack(message, command, UNSUPPORTED if rate is None else ACCEPTED)]
        if command in (mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                       mavlink.MAV_CMD_GET_HOME_POSITION):
            message_id = REQUESTED_MESSAGE.get(command, int(p[0]))
            reply = self.make(message_id, view)
            if reply is None:
                known = message_id in telemetry.MAKERS  # e.g. HOME_POSITION before the position is valid
                return [self.ack(message, command, mavlink.MAV_RESULT_TEMPORARILY_REJECTED if known else UNSUPPORTED)]
            return [self.ack(message, command, ACCEPTED), reply]
        view.stats[f"unsupported command {command}"] += 1
        return [self.ack(message, command, UNSUPPORTED)]

    def arm_allowed(self, view):
        refusal = self.missions.geofence.arm_refusal(view)
        return (False, refusal) if refusal else (True, "")

    def apply_mode(self, view, mode, variant):
        accepted, reason = C.set_mode(view.row, mode, view.t, view.settings, view.airframe)
        if accepted:
            view.row[C.C_MODE_VARIANT] = variant
        return accepted, reason

    # -- telemetry ----------------------------------------------------------------------------
    def make(self, message_id, view):
        """The message ``message_id`` of this vehicle now, or None."""
        if message_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return telemetry.heartbeat(view, self.autopilot, self.base_mode(view.row), self.custom_mode(view.row))
        if message_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mavlink.MAVLink_autopilot_version_message(self.capabilities, self.flight_sw_version, 0, 0, 0,
                                                             [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x5600 + view.system_id)
        maker = telemetry.MAKERS.get(message_id)
        return None if maker is None else maker(view)

    # -- targets ------------------------------------------------------------------------------
    def decode_target(self, view, message):
        """SET_POSITION_TARGET_LOCAL_NED -> world-frame target or None (``targets``)."""
        return targets.position_target(message, view.local_position(), frames.yaw_enu_to_ned(view.airframe[5]),
                                       view.origin, self.per_axis_targets)

    def decode_attitude_target(self, view, message):
        """SET_ATTITUDE_TARGET -> target or None (``targets``); PX4's thrust is a fraction of the
        maximum."""
        return targets.attitude_target(message)

    def accepts_target(self, view):
        return True


class Px4(Autopilot):
    """PX4 v1.14 as seen over MAVLink (MAV_AUTOPILOT_PX4)."""

    name = "px4"
    autopilot = modes.AUTOPILOT_PX4
    table = parameters.PX4_TABLE
    missions = Px4Missions()
    capabilities = _AUTOPILOT_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    flight_sw_version = (1 << 24) | (14 << 16) | (0 << 8) | 255  # 1.14.0, official release
    MODE_PARTS = {C.Mode.HOLD: (4, 3), C.Mode.TAKEOFF: (4, 2), C.Mode.LAND: (4, 6), C.Mode.RETURN: (4, 5),
                  C.Mode.OFFBOARD: (6, 0), C.Mode.POSITION: (3, 0)}
    AUTO_SUB_MODES = {2: C.Mode.TAKEOFF, 3: C.Mode.HOLD, 5: C.Mode.RETURN, 6: C.Mode.LAND}

    def settings(self, values):
        return parameters.px4_settings(values)

    def custom_mode(self, row):
        return modes.px4_custom_mode(*self.MODE_PARTS[C.Mode(int(row[C.C_MODE]))])

    def base_mode(self, row):
        flags = modes.MODE_FLAG_CUSTOM_MODE_ENABLED | modes.MODE_FLAG_STABILIZE_ENABLED | modes.MODE_FLAG_GUIDED_ENABLED
        flags |= (modes.MODE_FLAG_MANUAL_INPUT_ENABLED if row[C.C_MODE] == C.Mode.POSITION
                  else modes.MODE_FLAG_AUTO_ENABLED)
        return flags | (modes.MODE_FLAG_SAFETY_ARMED if row[C.C_ARMED] else 0)

    def mode_from_command(self, base_mode, main, sub):
        if not int(base_mode) & modes.MODE_FLAG_CUSTOM_MODE_ENABLED:
            return None
        main, sub = int(main), int(sub)
        if main == modes.PX4_MAIN_AUTO:
            mode = self.AUTO_SUB_MODES.get(sub)
        else:
            mode = {modes.PX4_MAIN_OFFBOARD: C.Mode.OFFBOARD, modes.PX4_MAIN_MODES["POSCTL"]: C.Mode.POSITION}.get(main)
        return None if mode is None else (mode, 0.0)

    def mode_from_set_mode(self, base_mode, custom_mode):
        return self.mode_from_command(base_mode, *modes.px4_mode_parts(custom_mode))

    def takeoff_altitude(self, view, altitude_amsl):
        """PX4: param7 is AMSL; NaN or below home + MIS_TAKEOFF_ALT is raised to that."""
        minimum = view.origin[2] + view.settings[C.S_TAKEOFF_ALTITUDE]
        if math.isnan(altitude_amsl):
            return minimum, ""
        altitude = view.origin[2] + (altitude_amsl - view.geodetic(view.origin)[2])
        if altitude < minimum:
            view.events.append((mavlink.MAV_SEVERITY_WARNING,
                                f"Using minimum takeoff altitude: {view.settings[C.S_TAKEOFF_ALTITUDE]:.2f} m"))
            altitude = minimum
        return float(altitude), ""


class ArduPilot(Autopilot):
    """ArduCopter 4.5 as seen over MAVLink (MAV_AUTOPILOT_ARDUPILOTMEGA)."""

    name = "ardupilot"
    autopilot = modes.AUTOPILOT_ARDUPILOTMEGA
    table = parameters.ARDUPILOT_TABLE
    missions = ArduPilotMissions()
    capabilities = _AUTOPILOT_CAPABILITIES | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    flight_sw_version = (4 << 24) | (5 << 16) | (7 << 8) | 255  # Copter 4.5.7
    per_axis_targets = False
    COPTER = modes.COPTER_MODES
    MODE_NUMBER = {C.Mode.TAKEOFF: COPTER["GUIDED"], C.Mode.LAND: COPTER["LAND"], C.Mode.RETURN: COPTER["RTL"],
                   C.Mode.OFFBOARD: COPTER["GUIDED"], C.Mode.POSITION: COPTER["POSHOLD"]}
    FROM_NUMBER = {COPTER["GUIDED"]: C.Mode.OFFBOARD, COPTER["LOITER"]: C.Mode.HOLD, COPTER["BRAKE"]: C.Mode.HOLD,
                   COPTER["LAND"]: C.Mode.LAND, COPTER["RTL"]: C.Mode.RETURN, COPTER["POSHOLD"]: C.Mode.POSITION}

    def settings(self, values):
        return parameters.ardupilot_settings(values)

    def initial_mode_variant(self):
        return float(self.COPTER["LOITER"])

    def custom_mode(self, row):
        mode = C.Mode(int(row[C.C_MODE]))
        if mode == C.Mode.HOLD:
            return int(row[C.C_MODE_VARIANT]) or self.COPTER["LOITER"]  # LOITER or BRAKE, as asked
        return self.MODE_NUMBER[mode]

    def base_mode(self, row):
        flags = (modes.MODE_FLAG_CUSTOM_MODE_ENABLED | modes.MODE_FLAG_STABILIZE_ENABLED
                 | modes.MODE_FLAG_MANUAL_INPUT_ENABLED)
        if row[C.C_MODE] in (C.Mode.OFFBOARD, C.Mode.TAKEOFF, C.Mode.RETURN, C.Mode.LAND):
            flags |= modes.MODE_FLAG_GUIDED_ENABLED
        return flags | (modes.MODE_FLAG_SAFETY_ARMED if row[C.C_ARMED] else 0)

    def mode_from_command(self, base_mode, number, _unused):
        mode = self.FROM_NUMBER.get(int(number))
        return None if mode is None else (mode, float(int(number)))

    def mode_from_set_mode(self, base_mode, custom_mode):
        return self.mode_from_command(base_mode, custom_mode, 0)

    def apply_mode(self, view, mode, variant):
        """ArduCopter's BRAKE holds where it stops, braking at BRAKE_MODE_DECEL_RATE (7.5 m/s^2,
        ``mode_brake.cpp``: the target is the stopping point), not where it was engaged."""
        was = view.row[C.C_MODE], view.row[C.C_MODE_VARIANT]
        accepted, reason = super().apply_mode(view, mode, variant)
        if accepted and mode == C.Mode.HOLD and int(variant) == self.COPTER["BRAKE"] and was != (mode, variant):
            v = view.airframe[6:8]
            view.row[C.C_HOLD.start:C.C_HOLD.start + 2] = view.airframe[0:2] + v * np.linalg.norm(v) / (2 * BRAKE_DECEL)
        return accepted, reason

    def arm_allowed(self, view):
        if view.row[C.C_MODE] in (C.Mode.LAND, C.Mode.RETURN):
            return False, "Arm: Mode not armable"
        return super().arm_allowed(view)

    def takeoff_altitude(self, view, altitude_above_home):
        """ArduCopter: armed, landed and in GUIDED; param7 = altitude above home (> 0)."""
        row = view.row
        if row[C.C_MODE] != C.Mode.OFFBOARD or not row[C.C_ARMED]:
            return None, "Takeoff rejected: need GUIDED mode and armed"
        if row[C.C_LANDED] != C.Landed.ON_GROUND:
            return None, "Takeoff rejected: already flying"
        if not altitude_above_home > 0:
            return None, "Takeoff rejected: altitude must be above home"
        return float(view.origin[2] + altitude_above_home), ""

    def accepts_target(self, view):
        return view.row[C.C_MODE] == C.Mode.OFFBOARD  # ArduCopter takes guided targets in GUIDED only

    def decode_attitude_target(self, view, message):
        target = targets.attitude_target(message)
        return None if target is None else targets.thrust_as_climb_rate(
            target, view.settings[C.S_MAX_CLIMB], view.settings[C.S_MAX_DESCENT])


AUTOPILOTS = {"px4": Px4, "ardupilot": ArduPilot}
