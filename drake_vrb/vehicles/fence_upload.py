"""The ground side of the vehicles' own fences: ``drake-vrb fly`` uploads the scenario's flight
volume to every vehicle, so that its autopilot is a backstop to drake-vrb's safety layer.

:func:`install_fences` runs, for all vehicles at once over one ``SwarmLink``: the fence items
(``drake_vrb.mavlink.fence.fence_items``) uploaded with the mission protocol (MISSION_COUNT,
then an item for each MISSION_REQUEST_INT or MISSION_REQUEST, until MISSION_ACK), downloaded
again (MISSION_REQUEST_LIST, MISSION_COUNT, MISSION_REQUEST_INT / MISSION_ITEM_INT) and
compared item for item; then the fence parameters (``fence_parameters``: the vertical limits
and the action) set with PARAM_SET in the type each vehicle reports, and read back. Anything
refused, lost or different raises :class:`FenceUploadError` naming the vehicle.

:func:`breach_reports` collects, per vehicle, what its autopilot said of its fence while it flew:
the STATUSTEXTs about the fence (PX4 "Geofence: ...", ArduPilot "... fence breached", "Fence
breach cleared") and ArduPilot's last FENCE_STATUS.
"""

import math
import struct

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink import modes
from drake_vrb.mavlink.fence import FENCE, FenceItem, describe, fence_items, fence_parameters

AUTOPILOT_COMPONENT = mavlink.MAV_COMP_ID_AUTOPILOT1
RESULT_NAMES = {key: value.name for key, value in mavlink.enums["MAV_MISSION_RESULT"].items()}
RETRY = 0.5  # wall s without an answer before a request is sent again
FENCE_WORDS = ("geofence", "fence breach")  # what the autopilots' breach texts contain


class FenceUploadError(RuntimeError):
    """A vehicle refused, lost or changed its fence; ``system_id`` names it."""

    def __init__(self, system_id, message):
        super().__init__(message)
        self.system_id = system_id


def _exchange(link, ids, start, step, timeout, what):
    """Run one mission-protocol exchange with every vehicle in ``ids`` at once: ``start(id)``
    sends its first message; ``step(id, message)`` handles each reply and returns True when that
    vehicle is done; after RETRY s of silence ``start`` is called again for ``resend`` (the
    vehicles re-ask on their own during an upload). FenceUploadError for a vehicle that has not
    finished within ``timeout`` wall s."""
    pending = set(ids)
    heard = {}
    with link.lock:
        for i in ids:
            link.vehicles[i].mission.clear()  # late answers to an earlier exchange
    for i in ids:
        start(i)
        heard[i] = link.clock()
    end = link.clock() + timeout
    while pending:
        link.poll(timeout=0.005)
        with link.lock:
            replies = {i: link.vehicles[i].mission[:] for i in pending}
            for i in pending:
                link.vehicles[i].mission.clear()
        for i, messages in replies.items():
            for message in messages:
                heard[i] = link.clock()
                if step(i, message):
                    pending.discard(i)
                    break
        now = link.clock()
        if now > end and pending:
            i = min(pending)
            text = link.vehicles[i].last_text()
            raise FenceUploadError(i, f"no answer to the fence {what} within {timeout:.1f} s"
                                   + (f" (it said: {text!r})" if text else ""))
        for i in pending:
            if now - heard[i] > RETRY:
                heard[i] = now
                start(i, resend=True)


def upload_items(link, ids, items, timeout=5.0):
    """Upload fence ``items`` to vehicles ``ids``; FenceUploadError unless each answers
    MISSION_ACK MAV_MISSION_ACCEPTED."""
    results = {}

    def start(i, resend=False):
        if resend and i in requested:
            return  # under way: the vehicle asks again itself
        link.send(i, mavlink.MAVLink_mission_count_message(i, AUTOPILOT_COMPONENT, len(items), FENCE))

    def step(i, message):
        if getattr(message, "mission_type", FENCE) != FENCE:
            return False
        if message.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            requested.add(i)
            if 0 <= message.seq < len(items):
                link.send(i, items[message.seq].message(i, AUTOPILOT_COMPONENT, message.seq))
            return False
        if message.get_type() == "MISSION_ACK":
            results[i] = message.type
            return True
        return False

    requested, since = set(), link.clock()
    _exchange(link, ids, start, step, timeout, "upload")
    for i in ids:
        if results[i] != mavlink.MAV_MISSION_ACCEPTED:
            record = link.vehicles[i]
            if link.wait_until(lambda: record.last_text(since), RETRY):  # the reasons may trail the ACK
                link.wait_until(lambda: False, 0.05)
            said = "; ".join(repr(text) for wall, _, text in record.texts if wall >= since)
            raise FenceUploadError(i, f"fence upload refused: {RESULT_NAMES.get(results[i], results[i])}"
                                   + (f" (it said: {said})" if said else ""))


def download_items(link, ids, timeout=5.0):
    """``{id: tuple of FenceItem}``: the fence each vehicle holds."""
    counts, items = {}, {i: {} for i in ids}

    def ask(i):
        seq = len(items[i])
        link.send(i, mavlink.MAVLink_mission_request_int_message(i, AUTOPILOT_COMPONENT, seq, FENCE))

    def start(i, resend=False):
        if i in counts:
            ask(i)
        else:
            link.send(i, mavlink.MAVLink_mission_request_list_message(i, AUTOPILOT_COMPONENT, FENCE))

    def step(i, message):
        kind = message.get_type()
        if getattr(message, "mission_type", FENCE) != FENCE:
            return False
        if kind == "MISSION_COUNT" and i not in counts:
            counts[i] = message.count
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM") and i in counts and message.seq == len(items[i]):
            items[i][message.seq] = FenceItem.from_message(message)
        elif kind == "MISSION_ACK":
            raise FenceUploadError(i, f"fence download refused: {RESULT_NAMES.get(message.type, message.type)}")
        else:
            return False
        if len(items[i]) == counts[i]:
            link.send(i, mavlink.MAVLink_mission_ack_message(i, AUTOPILOT_COMPONENT, mavlink.MAV_MISSION_ACCEPTED,
                                                             FENCE))
            return True
        ask(i)
        return False

    _exchange(link, ids, start, step, timeout, "download")
    return {i: tuple(items[i][k] for k in range(counts[i])) for i in ids}


def same_items(sent, held):
    """True if ``held`` (downloaded) is ``sent``: commands, positions (1e-7 deg) and param1 as
    the float32 the link carries. The frame may come back as another global frame (ArduPilot
    returns MAV_FRAME_GLOBAL)."""
    return len(sent) == len(held) and all(
        (a.command, a.x, a.y) == (b.command, b.x, b.y) and np.float32(a.param1) == np.float32(b.param1)
        for a, b in zip(sent, held))


def _wire_value(autopilot, param_type, value):
    """The float PARAM_SET carries: PX4 sends integers bytewise, ArduPilot as a cast float."""
    if param_type != mavlink.MAV_PARAM_TYPE_REAL32 and autopilot == modes.AUTOPILOT_PX4:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def set_parameters(link, wanted, timeout=3.0):
    """Set ``wanted`` = ``{id: {name: value}}`` (each parameter already read, so its type is
    known) and wait until every vehicle reports the values; FenceUploadError otherwise."""

    def agrees(i, name):
        reported = link.vehicles[i].params.get(name)
        return reported is not None and np.float32(reported) == np.float32(wanted[i][name])

    end = link.clock() + timeout
    while True:
        missing = [(i, name) for i in wanted for name in wanted[i] if not agrees(i, name)]
        if not missing:
            return
        if link.clock() > end:
            i, name = missing[0]
            raise FenceUploadError(i, f"{name} not set to {wanted[i][name]:g} (it reports "
                                   f"{link.vehicles[i].params.get(name)})")
        for i, name in missing:
            record = link.vehicles[i]
            param_type = record.param_types[name]
            link.send(i, mavlink.MAVLink_param_set_message(i, AUTOPILOT_COMPONENT, name.encode(),
                                                           _wire_value(record.autopilot, param_type, wanted[i][name]),
                                                           param_type))
        link.wait_until(lambda: all(agrees(i, name) for i, name in missing), RETRY)


def install_fences(link, ids, volume, reference, homes, action, timeout=5.0):
    """Upload ``volume`` (a FlightVolume, world frame about the geodetic ``reference``) as the
    fence of every vehicle in ``ids`` with breach ``action`` (``mavlink.fence.ACTIONS``); ``homes``
    ``{id: world height of its home}``. Returns the report ``{"items", "zones", "action",
    "parameters": {id: {name: value}}, "time"}`` (wall s since the link opened, as in
    ``link_log.npz``); FenceUploadError naming a vehicle otherwise."""
    items = fence_items(volume, reference)
    present = {}
    for i in ids:
        autopilot = link.vehicles[i].autopilot
        names = ("GF_ACTION", "GF_MAX_VER_DIST") if autopilot == modes.AUTOPILOT_PX4 else (
            "FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_ALT_MIN", "FENCE_MARGIN")
        present[i] = link.read_parameters(i, names)
        missing = [name for name in names if name not in present[i]]
        if missing:
            raise FenceUploadError(i, f"does not report the fence parameters {missing}")
    try:
        wanted = {i: fence_parameters(volume, link.vehicles[i].autopilot, homes[i], action,
                                      int(present[i].get("FENCE_TYPE", 0))) for i in ids}
    except ValueError as error:
        raise FenceUploadError(min(ids), str(error)) from None
    upload_items(link, ids, items, timeout)
    for i, held in download_items(link, ids, timeout).items():
        if not same_items(items, held):
            raise FenceUploadError(i, f"the fence read back differs from the one uploaded ({describe(held)} "
                                   f"instead of {describe(items)})")
    set_parameters(link, wanted, timeout)
    return {"items": len(items), "zones": describe(items), "action": action,
            "parameters": {str(i): {name: float(value) for name, value in wanted[i].items()} for i in ids},
            "time": link.clock() - link.start}


def breach_reports(link, ids, since=-math.inf):
    """``{id: {"texts": [...], "fence_status": {...} or None}}`` of the vehicles whose autopilots
    spoke of their fence ``since`` s after the link opened (module docstring)."""
    since += link.start
    out = {}
    for i in ids:
        record = link.vehicles.get(i)
        if record is None:
            continue
        texts = [text for wall, _, text in record.texts
                 if wall >= since and any(word in text.lower() for word in FENCE_WORDS)]
        status = record.fence_status
        if texts or (status is not None and status.breach_count):
            out[str(i)] = {"texts": texts, "fence_status": None if status is None else {
                "breach_status": status.breach_status, "breach_count": status.breach_count,
                "breach_type": status.breach_type, "breach_time_ms": status.breach_time}}
    return out
