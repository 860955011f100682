"""The simulated vehicles' mission protocol for fences, message by message: the upload handshake,
the download, clearing, and the answers PX4 and ArduPilot give to what goes wrong."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.geometry.flight_volume import FenceZone, FlightVolume
from drake_vrb.mavlink.fence import POLYGON_INCLUSION, FenceItem, fence_items
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.autopilots import ArduPilot, Px4
from drake_vrb.vehicles.mission_transfer import MAX_ITEMS, Transfer
from drake_vrb.vehicles.telemetry import Streams, VehicleView

REFERENCE = (47.397742, 8.545594, 488.0)
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
VOLUME = FlightVolume(inclusion=FenceZone(polygon=[[-10, -10], [10, -10], [10, 10], [-10, 10]]),
                      exclusions=[FenceZone(center=[5.0, 5.0], radius=2.0)])
ITEMS = fence_items(VOLUME, REFERENCE)
BOTH = pytest.mark.parametrize("autopilot", [Px4(), ArduPilot()], ids=["px4", "ardupilot"])


def wire(message, source=(255, 190)):
    buffer = message.pack(mavlink.MAVLink(None, *source))
    return mavlink.MAVLink(None, 1, 1).parse_buffer(buffer)[0]


def vehicle(autopilot, t=5.0):
    rows = C.initial_state(np.zeros((1, 3)), [0.0])
    values = autopilot.table.defaults([1])
    return VehicleView(0, 1, rows[0], values[0], autopilot.settings(values)[0], np.zeros(12), t, np.zeros(3),
                       REFERENCE, transfer=Transfer(), source=("link", "address"))


def send(autopilot, view, message, source=(255, 190)):
    return autopilot.handle(view, wire(message, source), Streams())


def item_message(item, seq, **changes):
    message = item.message(1, 1, seq)
    for name, value in changes.items():
        setattr(message, name, value)
    return message


def upload(autopilot, view, items, source=(255, 190)):
    """The whole upload as a ground station makes it; returns the vehicle's last reply."""
    (reply,) = send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, len(items), FENCE), source)
    while reply.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
        (reply,) = send(autopilot, view, items[reply.seq].message(1, 1, reply.seq), source)
    return reply


@BOTH
def test_a_fence_is_uploaded_downloaded_and_cleared(autopilot):
    view = vehicle(autopilot)
    (request,) = send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, len(ITEMS), FENCE))
    expected = "MISSION_REQUEST_INT" if isinstance(autopilot, Px4) else "MISSION_REQUEST"
    assert (request.get_type(), request.seq, request.mission_type) == (expected, 0, FENCE)
    assert (request.target_system, request.target_component) == (255, 190)
    for seq, item in enumerate(ITEMS):
        (reply,) = send(autopilot, view, item.message(1, 1, seq))
        if seq + 1 < len(ITEMS):
            assert (reply.get_type(), reply.seq) == (expected, seq + 1)
    assert (reply.get_type(), reply.type, reply.mission_type) == ("MISSION_ACK", mavlink.MAV_MISSION_ACCEPTED, FENCE)
    assert view.fence.items == ITEMS and len(view.fence.zones) == 2 and view.transfer.upload is None
    (count,) = send(autopilot, view, mavlink.MAVLink_mission_request_list_message(1, 1, FENCE))
    assert (count.get_type(), count.count, count.mission_type) == ("MISSION_COUNT", len(ITEMS), FENCE)
    frame = mavlink.MAV_FRAME_GLOBAL_INT if isinstance(autopilot, Px4) else mavlink.MAV_FRAME_GLOBAL
    for seq, item in enumerate(ITEMS):
        (back,) = send(autopilot, view, mavlink.MAVLink_mission_request_int_message(1, 1, seq, FENCE))
        assert back.get_type() == "MISSION_ITEM_INT" and FenceItem.from_message(back) == item.__class__(
            item.command, item.param1, item.x, item.y, frame)
        (as_float,) = send(autopilot, view, mavlink.MAVLink_mission_request_message(1, 1, seq, FENCE))
        assert as_float.get_type() == "MISSION_ITEM" and as_float.x == pytest.approx(item.x * 1e-7, abs=1e-5)
    (refused,) = send(autopilot, view, mavlink.MAVLink_mission_request_int_message(1, 1, len(ITEMS), FENCE))
    assert refused.type == (mavlink.MAV_MISSION_ERROR if isinstance(autopilot, Px4)
                            else mavlink.MAV_MISSION_INVALID_SEQUENCE)
    (cleared,) = send(autopilot, view, mavlink.MAVLink_mission_clear_all_message(1, 1, FENCE))
    assert cleared.type == mavlink.MAV_MISSION_ACCEPTED and view.fence is None
    assert upload(autopilot, view, ITEMS).type == mavlink.MAV_MISSION_ACCEPTED and view.fence is not None
    assert upload(autopilot, view, ()).type == mavlink.MAV_MISSION_ACCEPTED and view.fence is None  # count 0 clears
    (count,) = send(autopilot, view, mavlink.MAVLink_mission_request_list_message(1, 1, mavlink.MAV_MISSION_TYPE_RALLY))
    assert count.count == 0


@BOTH
def test_bad_uploads_get_the_answers_the_autopilots_give(autopilot):
    px4 = isinstance(autopilot, Px4)
    view = vehicle(autopilot)
    send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, len(ITEMS), FENCE))
    skipped = send(autopilot, view, ITEMS[1].message(1, 1, 1))  # out of sequence: the upload goes on
    assert [m.type for m in skipped] == ([] if px4 else [mavlink.MAV_MISSION_INVALID_SEQUENCE])
    other = send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, 2, FENCE), source=(250, 1))
    assert other[0].type == (mavlink.MAV_MISSION_ERROR if px4 else mavlink.MAV_MISSION_DENIED)
    assert other[0].target_system == 250
    (request,) = send(autopilot, view, ITEMS[0].message(1, 1, 0))
    assert request.seq == 1
    # A new count from the same station restarts an upload -- PX4 only before its first item.
    restart = send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, 1, FENCE))
    assert restart[0].type == mavlink.MAV_MISSION_ERROR if px4 else restart[0].seq == 0
    for changes, result in (({"frame": mavlink.MAV_FRAME_LOCAL_NED}, mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
                            ({"command": mavlink.MAV_CMD_NAV_WAYPOINT}, mavlink.MAV_MISSION_UNSUPPORTED)):
        view = vehicle(autopilot)
        send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, 1, FENCE))
        (ack,) = send(autopilot, view, item_message(ITEMS[4], 0, **changes))
        assert ack.type == result and view.transfer.upload is None
    (ack,) = send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, MAX_ITEMS + 1, FENCE))
    assert ack.type == mavlink.MAV_MISSION_NO_SPACE
    # Two vertices: PX4 refuses the first item; ArduPilot takes both and refuses the fence.
    pair = (FenceItem(POLYGON_INCLUSION, 2.0, 473977000, 85456000), FenceItem(POLYGON_INCLUSION, 2.0, 473978000,
                                                                                 85456000))
    view.events.clear()
    assert upload(autopilot, view, pair).type == mavlink.MAV_MISSION_ERROR
    if not px4:
        assert [text for _, text in view.events] == ["Invalid vertex count (2)", "Fence validation failed"]
        send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, 1, FENCE))
        (ack,) = send(autopilot, view, item_message(ITEMS[4], 0, param1=math.nan))
        assert ack.type == mavlink.MAV_MISSION_INVALID_PARAM1
    assert view.fence is None  # nothing replaced the (empty) fence


@BOTH
def test_a_silent_ground_station_is_asked_again_then_given_up(autopilot):
    px4 = isinstance(autopilot, Px4)
    missions = autopilot.missions
    view = vehicle(autopilot)
    send(autopilot, view, mavlink.MAVLink_mission_count_message(1, 1, len(ITEMS), FENCE))
    send(autopilot, view, ITEMS[0].message(1, 1, 0))
    view.t += missions.retry * 0.9
    assert missions.service(view) == []
    view.t += missions.retry * 0.2
    (again,) = missions.service(view)
    assert again.seq == 1 and again.target_system == 255
    view.t += missions.timeout
    replies = missions.service(view)
    assert view.transfer.upload is None
    if px4:
        assert replies == [] and view.events[-1] == (mavlink.MAV_SEVERITY_CRITICAL, "Operation timeout")
    else:
        assert replies[0].type == mavlink.MAV_MISSION_OPERATION_CANCELLED
        assert view.events[-1] == (mavlink.MAV_SEVERITY_WARNING, "Fence upload timeout")
    assert (missions.retry, missions.timeout) == ((0.25, 5.0) if px4 else (1.0, 8.0))


def test_px4_drops_zones_that_leave_out_home():
    """PX4 keeps the items (a download returns them) but discards a zone that home is outside
    of: here the exclusion circle about home (0, 0)."""
    volume = FlightVolume(inclusion=VOLUME.inclusion, exclusions=[FenceZone(center=[0.5, 0.0], radius=2.0)])
    items = fence_items(volume, REFERENCE)
    for autopilot, kept, said in ((Px4(), 1, ["Geofence invalid, doesn't contain Home position"]),
                                  (ArduPilot(), 2, [])):
        view = vehicle(autopilot)
        assert upload(autopilot, view, items).type == mavlink.MAV_MISSION_ACCEPTED
        assert view.fence.items == items and len(view.fence.zones) == kept
        assert [text for _, text in view.events] == said
