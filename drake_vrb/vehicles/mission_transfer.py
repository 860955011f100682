"""The mission protocol of the simulated vehicles: fences are uploaded, downloaded and cleared
as PX4 and ArduPilot do it; missions and rally points are not simulated.

Fence (``mission_type`` MAV_MISSION_TYPE_FENCE) upload: MISSION_COUNT, then the vehicle asks for
each item in turn (PX4 with MISSION_REQUEST_INT, ArduPilot with MISSION_REQUEST), takes
MISSION_ITEM_INT (or MISSION_ITEM), re-asks after a silence (PX4 250 ms, ArduPilot 1 s), gives up
after PX4's 5 s ("Operation timeout") or ArduPilot's 8 s ("Fence upload timeout",
MAV_MISSION_OPERATION_CANCELLED), and ends with MISSION_ACK; the fence then replaces the old one
(``drake_vrb.vehicles.geofence``). Download: MISSION_REQUEST_LIST -> MISSION_COUNT -> an item per
MISSION_REQUEST(_INT). MISSION_COUNT 0 or MISSION_CLEAR_ALL clears the fence.

Where the autopilots differ (PX4 ``modules/mavlink/mavlink_mission.cpp``; ArduPilot
``GCS_MAVLink/MissionItemProtocol.cpp``, ``MissionItemProtocol_Fence.cpp``,
``AC_PolyFence_loader::validate_fence``): an item out of sequence is ignored by PX4 and answered
MAV_MISSION_INVALID_SEQUENCE by ArduPilot (the upload goes on); an item in a frame that is not
global gets MAV_MISSION_UNSUPPORTED_FRAME and an unknown command MAV_MISSION_UNSUPPORTED from
both; PX4 answers MAV_MISSION_ERROR at once for a polygon vertex of fewer than 3 vertices, while
ArduPilot answers a non-finite or out-of-range param1 with MAV_MISSION_INVALID_PARAM1 and
validates the whole fence at the end (MAV_MISSION_ERROR with "Fence validation failed" and the
reason). Another ground station's upload while one runs gets MAV_MISSION_ERROR (PX4) or
MAV_MISSION_DENIED (ArduPilot); more than :data:`MAX_ITEMS` items MAV_MISSION_NO_SPACE. The
simulated PX4 refuses non-fence commands in a fence upload, which PX4 stores and skips.

Mission and rally uploads are answered at once with MISSION_ACK MAV_MISSION_UNSUPPORTED and a
STATUSTEXT (an empty one is accepted: it is what the vehicle holds); their lists are empty.
"""

import dataclasses
import math

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.fence import FENCE, FENCE_COMMANDS, POLYGONS, FenceItem, validation_error
from drake_vrb.vehicles.geofence import ArduPilotGeofence, Px4Geofence, load_fence

MAX_ITEMS = 256  # the simulated vehicles' fence storage
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
INT_FRAMES = {mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
              mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT}
TERRAIN_FRAMES = (mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)
ACCEPTED, ERROR = mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_ERROR


@dataclasses.dataclass
class Upload:
    """A fence upload under way: from ``partner`` (system, component), answered on ``source``
    (link, address); times on the vehicle's clock."""

    partner: tuple
    source: tuple
    count: int
    items: list = dataclasses.field(default_factory=list)
    received: float = 0.0
    requested: float = 0.0


@dataclasses.dataclass
class Transfer:
    """One vehicle's mission-protocol state (I/O, like a link's: the accepted fence itself is
    simulation state)."""

    upload: Upload = None


class MissionProtocol:
    """What both autopilots do (module docstring); subclasses give the differences: the
    flavour's ``geofence``, ``retry`` and ``timeout`` (s without the next item: ask again, give
    up), ``request_int`` (MISSION_REQUEST_INT or MISSION_REQUEST), the answers to a busy upload
    and to a bad request, and the hooks below."""

    # -- helpers -----------------------------------------------------------------------------------
    @staticmethod
    def for_me(view, message):
        return message.target_system in (0, view.system_id) and message.target_component in (0, 1, 190)

    @staticmethod
    def ack(message, result, mission_type=FENCE):
        return mavlink.MAVLink_mission_ack_message(message.get_srcSystem(), message.get_srcComponent(), result,
                                                   mission_type)

    def request(self, partner, seq):
        if self.request_int:
            return mavlink.MAVLink_mission_request_int_message(partner[0], partner[1], seq, FENCE)
        return mavlink.MAVLink_mission_request_message(partner[0], partner[1], seq, FENCE)

    def finish(self, view, message, result):
        view.transfer.upload = None
        return [self.ack(message, result)]

    # -- messages ------------------------------------------------------------------------------------
    def on_MISSION_COUNT(self, view, message, streams):
        if not self.for_me(view, message):
            return []
        if message.mission_type != FENCE:
            if message.count == 0:
                return [self.ack(message, ACCEPTED, message.mission_type)]
            view.stats["mission uploads refused"] += 1
            view.events.append((mavlink.MAV_SEVERITY_WARNING, "Mission upload rejected: missions not simulated"))
            return [self.ack(message, mavlink.MAV_MISSION_UNSUPPORTED, message.mission_type)]
        partner = (message.get_srcSystem(), message.get_srcComponent())
        upload = view.transfer.upload
        if upload is not None and (upload.partner != partner or not self.may_restart(upload)):
            return [self.ack(message, self.busy)]
        if message.count > MAX_ITEMS:
            view.transfer.upload = None
            return [self.ack(message, mavlink.MAV_MISSION_NO_SPACE)]
        if message.count == 0:
            view.fence = None
            return self.finish(view, message, ACCEPTED)
        view.transfer.upload = Upload(partner, view.source, message.count, received=view.t, requested=view.t)
        view.stats["fence uploads"] += 1
        return [self.request(partner, 0)]

    def on_MISSION_ITEM_INT(self, view, message, streams):
        if not self.for_me(view, message) or message.mission_type != FENCE:
            return []
        upload = view.transfer.upload
        if upload is None:
            return self.no_upload(view, message)
        if (message.get_srcSystem(), message.get_srcComponent()) != upload.partner:
            return self.not_partner(message)
        if message.seq != len(upload.items):
            return self.out_of_sequence(message)
        item = FenceItem.from_message(message)
        result = self.item_error(item)
        if result is not None:
            return self.finish(view, message, result)
        upload.items.append(item)
        upload.received = upload.requested = view.t
        if len(upload.items) < upload.count:
            return [self.request(upload.partner, len(upload.items))]
        return self.finish(view, message, self.complete(view, tuple(upload.items)))

    on_MISSION_ITEM = on_MISSION_ITEM_INT

    def on_MISSION_REQUEST_LIST(self, view, message, streams):
        if not self.for_me(view, message):
            return []
        count = len(view.fence.items) if message.mission_type == FENCE and view.fence is not None else 0
        return [mavlink.MAVLink_mission_count_message(message.get_srcSystem(), message.get_srcComponent(), count,
                                                      message.mission_type)]

    def on_MISSION_REQUEST_INT(self, view, message, streams):
        if not self.for_me(view, message):
            return []
        items = view.fence.items if message.mission_type == FENCE and view.fence is not None else ()
        if not 0 <= message.seq < len(items):
            return [self.ack(message, self.bad_request, message.mission_type)]
        reply = items[message.seq].message(message.get_srcSystem(), message.get_srcComponent(), message.seq)
        reply.frame = self.download_frame(items[message.seq])
        if message.get_type() == "MISSION_REQUEST":
            return [mavlink.MAVLink_mission_item_message(
                reply.target_system, reply.target_component, reply.seq, reply.frame, reply.command, 0, 0,
                reply.param1, reply.param2, 0.0, 0.0, reply.x * 1e-7, reply.y * 1e-7, 0.0, FENCE)]
        return [reply]

    on_MISSION_REQUEST = on_MISSION_REQUEST_INT

    def on_MISSION_ACK(self, view, message, streams):
        return []  # a ground station's end of a download

    def on_MISSION_CLEAR_ALL(self, view, message, streams):
        if not self.for_me(view, message):
            return []
        if message.mission_type == FENCE:
            view.fence = None
        return [self.ack(message, ACCEPTED, message.mission_type)]

    def service(self, view):
        """Replies due without a message (asking again, giving up) for the upload under way."""
        upload = view.transfer.upload
        if view.t - upload.received > self.timeout:
            view.transfer.upload = None
            return self.timed_out(view, upload)
        if view.t - upload.requested > self.retry:
            upload.requested = view.t
            return [self.request(upload.partner, len(upload.items))]
        return []

    def complete(self, view, items):
        view.fence = self.geofence.loaded(view, load_fence(items, view.world_reference))
        return ACCEPTED


class Px4Missions(MissionProtocol):
    geofence = Px4Geofence()
    retry, timeout = 0.25, 5.0  # MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT, _PROTOCOL_TIMEOUT_DEFAULT
    request_int = True
    busy = bad_request = ERROR

    @staticmethod
    def may_restart(upload):
        return not upload.items  # PX4: a repeated MISSION_COUNT before the first item (our request was lost)

    def no_upload(self, view, message):
        view.events.append((mavlink.MAV_SEVERITY_CRITICAL, "IGN MISSION_ITEM: No transfer"))
        return [self.ack(message, ERROR)]

    def not_partner(self, message):
        return []

    def out_of_sequence(self, message):
        return []

    @staticmethod
    def item_error(item):
        if item.frame not in GLOBAL_FRAMES:
            return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        if item.command not in FENCE_COMMANDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        if item.command in POLYGONS and int(item.param1 + 0.5) < 3:
            return ERROR  # "Fence: too few vertices"
        return None

    @staticmethod
    def download_frame(item):
        return INT_FRAMES.get(item.frame, item.frame)  # sent back in int mode

    def timed_out(self, view, upload):
        view.events.append((mavlink.MAV_SEVERITY_CRITICAL, "Operation timeout"))
        return []


class ArduPilotMissions(MissionProtocol):
    geofence = ArduPilotGeofence()
    retry, timeout = 1.0, 8.0  # MissionItemProtocol::update, upload_timeout_ms
    request_int = False
    busy = mavlink.MAV_MISSION_DENIED
    bad_request = mavlink.MAV_MISSION_INVALID_SEQUENCE

    @staticmethod
    def may_restart(upload):
        return True

    def no_upload(self, view, message):
        return []

    def not_partner(self, message):
        return [self.ack(message, mavlink.MAV_MISSION_DENIED)]

    def out_of_sequence(self, message):
        return [self.ack(message, mavlink.MAV_MISSION_INVALID_SEQUENCE)]

    @staticmethod
    def item_error(item):
        if item.frame not in GLOBAL_FRAMES + TERRAIN_FRAMES:
            return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        if not math.isfinite(item.param1) or (item.command in POLYGONS and not 0 <= item.param1 <= 255):
            return mavlink.MAV_MISSION_INVALID_PARAM1
        if item.command not in FENCE_COMMANDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        return None

    @staticmethod
    def download_frame(item):
        return mavlink.MAV_FRAME_GLOBAL  # get_item_as_mission_item leaves the frame unset

    def complete(self, view, items):
        problem = validation_error(items)
        if problem is not None:
            view.events += [(mavlink.MAV_SEVERITY_WARNING, problem), (mavlink.MAV_SEVERITY_WARNING,
                                                                      "Fence validation failed")]
            return ERROR
        return super().complete(view, items)

    def timed_out(self, view, upload):
        view.events.append((mavlink.MAV_SEVERITY_WARNING, "Fence upload timeout"))
        return [mavlink.MAVLink_mission_ack_message(*upload.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED, FENCE)]
