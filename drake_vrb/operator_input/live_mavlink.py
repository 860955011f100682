"""Live input from MAVLink MANUAL_CONTROL (e.g. QGroundControl's virtual or USB joystick), one
operator at a time.

pymavlink picks its wire protocol from the MAVLINK20 environment variable when it is first
imported, so it is imported when a source is made (``mavlink.endpoints.import_mavutil``), not
with this module.

Who may fly: the first sender (system id, component id) of a valid MANUAL_CONTROL owns the
session until its input goes stale (``stale_timeout``), then the next valid sender takes over;
with ``allowed_system_ids`` only those ground stations may. Messages from our own system id
(spoofed), from other ids, from a sender while another owns the session, out-of-range axes
and -- with a signing key -- unsigned, wrongly signed or replayed messages are rejected and
counted by reason (``input_report``). Button edges are tracked per sender, so two stations
with different buttons held never fake a press.
"""

import logging
import math
import os
import time as _time
from collections import OrderedDict

import numpy as np

from drake_vrb.mavlink.endpoints import import_mavutil, parse_endpoint
from drake_vrb.mavlink.links import receive_messages
from drake_vrb.mavlink.signing import SignedLink
from drake_vrb.operator_input.live import LiveOperatorSource, PollResult, rising_edges

logger = logging.getLogger("drake_vrb.operator_input")

__all__ = ["MAVLINK_INVALID_AXIS", "MavlinkManualControlSource", "import_mavutil", "manual_control_to_command"]

MAVLINK_INVALID_AXIS = 32767  # INT16_MAX: "axis not provided" in MANUAL_CONTROL
DEFAULT_ENDPOINT = "udpin:127.0.0.1:14550"
MAX_BUTTON_BIT = 15  # MANUAL_CONTROL.buttons is 16 bits
MAX_TRACKED_SENDERS = 256
# Why a MANUAL_CONTROL (or any signed-link packet) was not used; keys of input_report().
REJECTION_REASONS = ("out_of_range", "own_system_id", "not_allowed", "other_sender", "unsigned",
                     "bad_signature", "replayed", "stale_stream", "malformed")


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


class MavlinkManualControlSource(LiveOperatorSource):
    """MAVLink MANUAL_CONTROL (e.g. QGroundControl's joystick) received with pymavlink.

    .. pydrake_system::

        name: MavlinkManualControlSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    Ports as every live source (:class:`drake_vrb.operator_input.live.LiveOperatorSource`).

    ``endpoint``: a connection string (``mavlink.endpoints``), default
    ``udpin:127.0.0.1:14550``: listen on loopback (replies go to the senders). With
    QGroundControl on the same machine (it listens on 14550 itself) use
    ``udpout:127.0.0.1:14550``. Axis mapping: see ``manual_control_to_command`` (x forward =
    pitch, y right = roll, r yaw (clockwise +), z throttle 0..1000 with 500 = hold altitude).
    ``buttons`` bitmask: bit ``formation_buttons[k]`` (default bit k, at most 15) requests
    formation k on its rising edge. Messages addressed to another system (``target`` not 0
    nor ``system_id``) are ignored. Who may fly (one sender at a time, ``allowed_system_ids``,
    our own id refused) and what is rejected: the module docstring. ``signing_key`` (32
    bytes, ``mavlink.signing.load_signing_key``): accept only MAVLink 2 messages signed with it
    (``mavlink.signing.SignedLink``) and sign ours. The source answers with a HEARTBEAT
    (MAV_TYPE_QUADROTOR) every ``heartbeat_period`` wall-clock seconds so that a ground station
    lists the swarm as a vehicle. Reading is non-blocking (drains the socket at every tick, each
    UDP datagram parsed on its own: ``mavlink.links``); the input goes stale when no valid
    MANUAL_CONTROL arrived for ``stale_timeout`` s.
    """

    def __init__(self, formation_names, *, endpoint: str = DEFAULT_ENDPOINT,
                 system_id: int = 1, component_id: int = 1, heartbeat_period: float = 1.0,
                 throttle_range: str = "0..1000", signing_key: bytes | None = None,
                 allowed_system_ids=None, **kwargs):
        manual_control_to_command(0, 0, 500, 0, throttle_range)  # validates throttle_range
        if not 1 <= int(system_id) <= 255:
            raise ValueError(f"system_id: expected 1..255, got {system_id}")
        allowed = None if not allowed_system_ids else sorted({int(i) for i in allowed_system_ids})
        if allowed and not all(1 <= i <= 255 for i in allowed):
            raise ValueError(f"allowed_system_ids: expected system ids in 1..255, got {allowed}")
        if allowed and int(system_id) in allowed:
            raise ValueError(f"allowed_system_ids: {system_id} is the swarm's own system id")
        self.endpoint = parse_endpoint(endpoint)
        mavutil = import_mavutil()
        if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            logger.warning("pymavlink was imported for MAVLink 1 before drake_vrb set MAVLINK20=1: "
                           "MAVLink 2 frames (QGroundControl's default) will not parse; set "
                           "MAVLINK20=1 in the environment")
        self._mavutil = mavutil
        self.system_id = int(system_id)
        self.allowed_system_ids = allowed
        self.throttle_range = throttle_range
        self.heartbeat_period = float(heartbeat_period)
        device, options = self.endpoint.connection_arguments()
        if self.endpoint.kind == "serial" and not os.path.exists(device):
            raise ValueError(f"mavlink endpoint {self.endpoint}: no serial device {device}")
        try:
            self._connection = mavutil.mavlink_connection(
                device, source_system=self.system_id, source_component=int(component_id), **options)
        except ModuleNotFoundError as error:  # pymavlink opens serial ports with pyserial
            raise ValueError(f"mavlink endpoint {self.endpoint}: needs the {error.name} module "
                             f"(pip install pyserial)") from None
        except Exception as error:  # pymavlink raises bare exceptions for unusable ports
            raise ValueError(f"mavlink endpoint {self.endpoint}: {error}") from None
        self.signed_link = None if signing_key is None else SignedLink(self._connection, signing_key)
        self._senders = OrderedDict()  # (system, component) -> last buttons mask, newest last
        self._owner, self._owner_time = None, -math.inf
        self._counts = dict.fromkeys(("ignored_other_target", "owner_changes") + REJECTION_REASONS, 0)
        self._last_heartbeat = -math.inf
        self.heartbeats_sent = 0
        super().__init__(formation_names, **kwargs)
        if max(self.formation_buttons, default=0) > MAX_BUTTON_BIT:
            self.close()
            raise ValueError(f"formation_buttons: MANUAL_CONTROL has button bits 0..{MAX_BUTTON_BIT}, got "
                             f"{self.formation_buttons}")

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

    def _reject(self, reason):
        self._counts[reason] += 1
        return 1

    def _take_session(self, sender, t):
        """Whether ``sender`` may fly now: it owns the session, or the owner is stale."""
        if sender != self._owner and t - self._owner_time > self.stale_timeout:
            if self._owner is not None:
                self._counts["owner_changes"] += 1
            log = logger.warning if self._owner is not None else logger.info
            log("%s: MAVLink operator input from system %d component %d from t=%.3f s on",
                self.get_name(), sender[0], sender[1], t)
            self._owner = sender
        return sender == self._owner

    def _poll(self, t):
        self._send_heartbeat()
        signing_before = self.signed_link.counters.rejected if self.signed_link else 0
        latest, rejects, pressed, detail, received = None, 0, [], "", 0
        for message in receive_messages(self._connection):
            kind = message.get_type()
            if kind == "BAD_DATA":
                if "signature" not in str(getattr(message, "reason", "")):  # signing counts its own
                    rejects += self._reject("malformed")
                    detail = f"malformed MAVLink data ({getattr(message, 'reason', '')})"
                continue
            if kind != "MANUAL_CONTROL":
                continue
            if message.target not in (0, self.system_id):
                self._counts["ignored_other_target"] += 1
                continue
            received += 1
            sender = (message.get_srcSystem(), message.get_srcComponent())
            if sender[0] == self.system_id:
                rejects += self._reject("own_system_id")
                detail = f"MANUAL_CONTROL claiming the swarm's own system id {self.system_id}"
                continue
            if self.allowed_system_ids and sender[0] not in self.allowed_system_ids:
                rejects += self._reject("not_allowed")
                detail = f"MANUAL_CONTROL from system {sender[0]}, not in {self.allowed_system_ids}"
                continue
            command, valid = manual_control_to_command(message.x, message.y, message.z, message.r,
                                                       self.throttle_range)
            if not valid:
                rejects += self._reject("out_of_range")
                detail = (f"MANUAL_CONTROL x={message.x} y={message.y} z={message.z} r={message.r} "
                          f"out of range")
                continue
            previous = self._senders.pop(sender, 0)
            self._senders[sender] = int(message.buttons)
            if len(self._senders) > MAX_TRACKED_SENDERS:
                self._senders.popitem(last=False)
            if not self._take_session(sender, t):
                rejects += self._reject("other_sender")
                detail = (f"MANUAL_CONTROL from system {sender[0]} component {sender[1]} while system "
                          f"{self._owner[0]} component {self._owner[1]} flies")
                continue
            self._owner_time = t
            for bit in rising_edges(previous, message.buttons):
                index = self.formation_for_button(bit)
                if index is not None:
                    pressed.append(index)
            latest = command
        if self.signed_link is not None:
            new = self.signed_link.counters.rejected - signing_before
            if new:
                rejects += new
                detail = detail or "MAVLink message without a valid signature (unsigned, wrong key or replayed)"
        return PollResult(command=latest, pressed=pressed, new_rejects=rejects, detail=detail,
                          received=received)

    def _device_report(self):
        report = dict(self._counts)
        report["owner"] = None if self._owner is None else {"system_id": self._owner[0],
                                                            "component_id": self._owner[1]}
        report["allowed_system_ids"] = self.allowed_system_ids
        report["signed"] = self.signed_link is not None
        if self.signed_link is not None:
            counters = self.signed_link.counters
            report.update(unsigned=counters.unsigned, bad_signature=counters.bad_signature,
                          replayed=counters.replayed, stale_stream=counters.stale_stream,
                          signed_accepted=counters.accepted)
        return report

    def close(self):
        try:
            self._connection.close()
        except Exception:  # noqa: BLE001 - closing a dead socket
            pass
        super().close()
