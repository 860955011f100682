"""Live input from MAVLink MANUAL_CONTROL (e.g. QGroundControl's virtual or USB joystick).

pymavlink picks its wire protocol from the MAVLINK20 environment variable when it is first
imported, so it is imported when a source is made (after this module sets MAVLINK20=1), not
with this module.
"""

import logging
import math
import os
import time as _time

import numpy as np

from drake_vrb.operator_input.live import LiveOperatorSource, PollResult, rising_edges

logger = logging.getLogger("drake_vrb.operator_input")


MAVLINK_INVALID_AXIS = 32767  # INT16_MAX: "axis not provided" in MANUAL_CONTROL


def manual_control_to_command(x, y, z, r, throttle_range: str = "0..1000"):
    """MAVLink MANUAL_CONTROL axes -> ``(command (4,), valid: bool)``.

    x forward (pitch), y right (roll), r yaw clockwise-positive (NED; so yaw_rate = -r), each in
    [-1000, 1000]; z throttle in 0..1000 (QGroundControl; 500 = hold altitude) or, with
    ``throttle_range="-1000..1000"``, in [-1000, 1000].  INT16_MAX marks an axis the sender does
    not provide: it reads as neutral.  Any other value out of range (or non-finite) makes the
    sample invalid.
    """
    def axis(value, low, high, scale, offset=0.0):
        if value == MAVLINK_INVALID_AXIS:
            return 0.0, True
        value = float(value)
        if not (math.isfinite(value) and low <= value <= high):
            return math.nan, False
        return (value - offset) / scale, True

    if throttle_range == "0..1000":
        z_args = (0.0, 1000.0, 500.0, 500.0)
    elif throttle_range == "-1000..1000":
        z_args = (-1000.0, 1000.0, 1000.0, 0.0)
    else:
        raise ValueError(f"throttle_range: expected '0..1000' or '-1000..1000', got {throttle_range!r}")
    pitch, ok_x = axis(x, -1000.0, 1000.0, 1000.0)
    roll, ok_y = axis(y, -1000.0, 1000.0, 1000.0)
    throttle, ok_z = axis(z, *z_args)
    yaw, ok_r = axis(r, -1000.0, 1000.0, 1000.0)
    command = np.array([roll, pitch, -yaw, throttle])
    return command, bool(ok_x and ok_y and ok_z and ok_r)


def import_mavutil():
    # MAVLink 2 parsing also accepts MAVLink 1 frames; QGroundControl speaks MAVLink 2.  pymavlink
    # picks its wire protocol from MAVLINK20 at import time.
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        logger.warning("pymavlink was imported for MAVLink 1 before drake_vrb set MAVLINK20=1: "
                       "MAVLink 2 frames (QGroundControl's default) will not parse; set "
                       "MAVLINK20=1 in the environment")
    return mavutil


class MavlinkManualControlSource(LiveOperatorSource):
    """MAVLink MANUAL_CONTROL (e.g. QGroundControl's joystick) received with pymavlink.

    .. pydrake_system::

        name: MavlinkManualControlSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    Ports as every live source (:class:`drake_vrb.operator_input.live.LiveOperatorSource`).

    ``endpoint``: a pymavlink connection string, default ``udpin:0.0.0.0:14550`` (listen; reply
    to whoever sent last).  With QGroundControl on the same machine (it listens on 14550 itself)
    use ``udpout:127.0.0.1:14550``.  Axis mapping: see ``manual_control_to_command`` (x forward
    = pitch, y right = roll, r yaw (clockwise +), z throttle 0..1000 with 500 = hold altitude).
    ``buttons`` bitmask: bit ``formation_buttons[k]`` (default bit k) requests formation k on its
    rising edge.  Messages addressed to another system (``target`` not 0 nor ``system_id``) are
    ignored.  The source answers with a HEARTBEAT (MAV_TYPE_QUADROTOR) every
    ``heartbeat_period`` wall-clock seconds so that a ground station lists the swarm as a
    vehicle.  Reading is non-blocking (drains the socket at every tick); the input goes stale
    when no valid MANUAL_CONTROL arrived for ``stale_timeout`` s.
    """

    def __init__(self, formation_names, *, endpoint: str = "udpin:0.0.0.0:14550",
                 system_id: int = 1, component_id: int = 1, heartbeat_period: float = 1.0,
                 throttle_range: str = "0..1000", **kwargs):
        manual_control_to_command(0, 0, 500, 0, throttle_range)  # validates throttle_range
        mavutil = import_mavutil()
        self._mavutil = mavutil
        self.endpoint = endpoint
        self.system_id = int(system_id)
        self.throttle_range = throttle_range
        self.heartbeat_period = float(heartbeat_period)
        try:
            self._connection = mavutil.mavlink_connection(
                endpoint, source_system=self.system_id, source_component=int(component_id))
        except Exception as error:  # pymavlink raises bare exceptions for bad strings/ports
            raise ValueError(f"mavlink endpoint {endpoint!r}: {error}") from error
        self._previous_buttons = 0
        self._last_heartbeat = -math.inf
        self.heartbeats_sent = 0
        super().__init__(formation_names, **kwargs)

    def _send_heartbeat(self):
        now = _time.monotonic()
        if now - self._last_heartbeat < self.heartbeat_period:
            return
        self._last_heartbeat = now
        m = self._mavutil.mavlink
        try:
            self._connection.mav.heartbeat_send(
                m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC,
                m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED,
                0, m.MAV_STATE_ACTIVE)
            self.heartbeats_sent += 1
        except OSError as error:  # e.g. udpout to an unreachable host
            logger.debug("heartbeat not sent: %s", error)

    def _poll(self, t):
        self._send_heartbeat()
        latest, rejects, pressed, detail, received = None, 0, [], "", 0
        while True:
            try:
                message = self._connection.recv_msg()
            except (OSError, ValueError) as error:
                logger.debug("mavlink receive error: %s", error)
                break
            if message is None:
                break
            if message.get_type() != "MANUAL_CONTROL":
                continue
            if message.target not in (0, self.system_id):
                continue
            received += 1
            command, valid = manual_control_to_command(message.x, message.y, message.z, message.r,
                                                       self.throttle_range)
            if not valid:
                rejects += 1
                detail = (f"MANUAL_CONTROL x={message.x} y={message.y} z={message.z} r={message.r} "
                          f"out of range")
                continue
            for bit in rising_edges(self._previous_buttons, message.buttons):
                index = self.formation_for_button(bit)
                if index is not None:
                    pressed.append(index)
            self._previous_buttons = int(message.buttons)
            latest = command
        return PollResult(command=latest, pressed=pressed, new_rejects=rejects, detail=detail,
                          received=received)

    def close(self):
        try:
            self._connection.close()
        except Exception:  # noqa: BLE001 - closing a dead socket
            pass
        super().close()
