"""``MavlinkVehicles``: the MAVLink side of N simulated vehicles, one LeafSystem for all of them.

Every ``period`` (the vehicles' clock) it reads every vehicle link that has data, lets the
vehicle's autopilot flavour (``drake_vrb.vehicles.autopilots``) answer each message and act on
it, advances the commanders (``drake_vrb.vehicles.commander.step``), checks the geofences
(``drake_vrb.vehicles.geofence``) and takes the autopilots' actions on a breach, sends the
STATUSTEXTs and the telemetry that is due on each link, and outputs the onboard setpoints that the
onboard controller tracks. The commander rows and the parameter values are discrete state in the
Context, the fences uploaded to the vehicles abstract state (what the simulation depends on); the
sockets, the mission-protocol transfers under way, the per-link stream schedules (wall clock:
ground stations time out on it) and traffic counters are I/O kept on the object.
"""

import collections
import logging
import selectors
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.math.checks import check_positive
from drake_vrb.math.layouts import STATE_SIZE
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles import geofence
from drake_vrb.vehicles.mission_transfer import Transfer
from drake_vrb.vehicles.onboard_control import SETPOINT_SIZE
from drake_vrb.vehicles.telemetry import Streams, VehicleView

logger = logging.getLogger("drake_vrb.vehicles")


class MavlinkVehicles(LeafSystem):
    """The MAVLink protocol, commander and telemetry of N simulated vehicles.

    .. pydrake_system::

        name: MavlinkVehicles
        input_ports:
        - state
        output_ports:
        - setpoint

    ``state`` (12N): the airframes' Drake states ``(N, 12)`` (world frame ENU, z up).
    ``setpoint`` (21N): onboard setpoints ``(N, 21)`` (``drake_vrb.vehicles.onboard_control``),
    computed from the commander rows in discrete state.

    Args:
        autopilot: an ``autopilots.Px4()`` or ``autopilots.ArduPilot()``.
        system_ids: ``(N,)`` MAVLink system ids.
        links: per vehicle, the list of its ``UdpLink``s (sockets already bound).
        spawn_positions: ``(N, 3)`` world positions where the vehicles stand at boot (their homes
            and local NED origins); ``spawn_yaws`` ``(N,)`` ENU headings.
        world_reference: ``(lat deg, lon deg, alt m)`` of the world origin.
        period: s of the vehicles' clock between link reads.
        signing_factory: ``key -> object with setup(link)`` used when a ground station sends
            SETUP_SIGNING (None: SETUP_SIGNING is refused and counted).
        wall_clock: the clock of the telemetry streams (``time.monotonic``).
        parameters: ``{name: value}`` set on every vehicle at boot (as a SITL startup script would).
    """

    def __init__(self, autopilot, system_ids, links, spawn_positions, spawn_yaws, world_reference, period,
                 signing_factory=None, wall_clock=time.monotonic, parameters=None):
        super().__init__()
        self.autopilot = autopilot
        self.system_ids = [int(i) for i in system_ids]
        self.num_vehicles = n = len(self.system_ids)
        if len(links) != n:
            raise ValueError(f"MavlinkVehicles links: expected one list per vehicle ({n}), got {len(links)}")
        self.links = [list(vehicle_links) for vehicle_links in links]
        self.spawn_positions = np.asarray(spawn_positions, dtype=float).reshape(n, 3)
        self.world_reference = tuple(float(v) for v in world_reference)
        self.period = check_positive(period, "MavlinkVehicles period")
        self.signing_factory = signing_factory
        self.wall_clock = wall_clock
        self.streams = {id(link): Streams() for vehicle_links in self.links for link in vehicle_links}
        self.stats = [collections.Counter() for _ in range(n)]
        self.transfers = [Transfer() for _ in range(n)]
        self._settings = (None, None)  # (parameter bytes, settings): they change only on PARAM_SET
        self._owner = {}
        self._selector = selectors.DefaultSelector()
        for i, vehicle_links in enumerate(self.links):
            for link in vehicle_links:
                self._owner[id(link)] = i
                self._selector.register(link.sock, selectors.EVENT_READ, link)

        rows = C.initial_state(self.spawn_positions, spawn_yaws)
        rows[:, C.C_MODE_VARIANT] = autopilot.initial_mode_variant()
        self._rows_index = self.DeclareDiscreteState(rows.reshape(-1))
        values = autopilot.table.defaults(self.system_ids)
        for name, value in (parameters or {}).items():
            if name not in autopilot.table.names:
                raise ValueError(f"parameter {name!r}: not a parameter of the simulated {autopilot.name}; expected "
                                 f"one of {autopilot.table.names}")
            values[:, autopilot.table.index(name)] = float(value)
        self._params_index = self.DeclareDiscreteState(values.reshape(-1))
        self._fences_index = self.DeclareAbstractState(AbstractValue.Make(geofence.FenceStore([None] * n)))
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._setpoint_port = self.DeclareVectorOutputPort("setpoint", SETPOINT_SIZE * n, self._calc_setpoint,
                                                           {self.xd_ticket()})
        self.DeclarePeriodicUnrestrictedUpdateEvent(self.period, 0.0, self._update)

    def get_state_input_port(self):
        return self._state_port

    def get_setpoint_output_port(self):
        return self._setpoint_port

    # -- state access -------------------------------------------------------------------------
    def commander_rows(self, context):
        """``(N, commander.STATE_SIZE)`` commander rows in this system's ``context``."""
        return context.get_discrete_state(self._rows_index).get_value().reshape(self.num_vehicles, C.STATE_SIZE)

    def parameter_values(self, context):
        """``(N, P)`` parameter values in ``context``."""
        return context.get_discrete_state(self._params_index).get_value().reshape(self.num_vehicles, -1)

    def fences(self, context):
        """The N vehicles' fences (``geofence.VehicleFence`` or None) in ``context``."""
        return context.get_abstract_state(self._fences_index).get_value().fences

    def settings(self, values):
        """Commander settings of parameter rows ``values`` (cached: they rarely change)."""
        key = values.tobytes()
        if self._settings[0] != key:
            self._settings = (key, self.autopilot.settings(values))
        return self._settings[1].copy()

    def _calc_setpoint(self, context, output):
        settings = self.settings(self.parameter_values(context))
        output.SetFromVector(C.onboard_setpoints(self.commander_rows(context), settings).reshape(-1))

    # -- the update: read, act, step, stream ----------------------------------------------------
    def _update(self, context, state):
        t = context.get_time()
        airframes = self._state_port.Eval(context).reshape(self.num_vehicles, STATE_SIZE)
        rows = self.commander_rows(context).copy()
        values = self.parameter_values(context).copy()
        settings = self.settings(values)
        fences = self.fences(context)
        views = [VehicleView(i, self.system_ids[i], rows[i], values[i], settings[i], airframes[i], t,
                             self.spawn_positions[i], self.world_reference, stats=self.stats[i], fence=fences[i],
                             transfer=self.transfers[i])
                 for i in range(self.num_vehicles)]
        for key, _ in self._selector.select(timeout=0):
            link = key.data
            view = views[self._owner[id(link)]]
            for message, address in link.receive():
                self._receive(view, link, message, address)
        for view in views:
            if view.transfer.upload is not None:  # asking again, giving up
                link, address = view.transfer.upload.source
                for reply in self.autopilot.missions.service(view):
                    link.send(reply, address)
        rows, events = C.step(rows, airframes, settings, t, self.period)
        for i, severity, text in events:
            views[i].events.append((severity, text))
        for view in views:
            view.row = rows[view.index]  # step returned new rows: the fence and the streams see them
        self._check_fences(views, rows, airframes, settings, t)
        now = self.wall_clock()
        for view in views:
            for severity, text in view.events:
                logger.info("vehicle %d: %s", view.system_id, text)
                for link in self.links[view.index]:
                    link.send(mavlink.MAVLink_statustext_message(severity, text.encode()[:50]))
            view.events.clear()
            for link in self.links[view.index]:
                for message_id in self.streams[id(link)].due(now):
                    message = self.autopilot.make(message_id, view)
                    if message is not None:
                        link.send(message)
        discrete_state = state.get_mutable_discrete_state()
        discrete_state.get_mutable_vector(self._rows_index).SetFromVector(rows.reshape(-1))
        discrete_state.get_mutable_vector(self._params_index).SetFromVector(values.reshape(-1))
        if any(view.fence is not fence for view, fence in zip(views, fences)):
            state.get_mutable_abstract_state(self._fences_index).set_value(
                geofence.FenceStore([view.fence for view in views]))

    def _check_fences(self, views, rows, airframes, settings, t):
        """The geofence of every vehicle that is due; a new breach is acted on while armed, and
        its FENCE_STATUS (ArduPilot) goes out at once."""
        flavour = self.autopilot.missions.geofence
        for i, new, old, excess in geofence.check(rows, airframes, settings, [view.fence for view in views], t):
            view = views[i]
            if not new:
                flavour.cleared(view)
                continue
            view.stats["fence breaches"] += 1
            if view.row[C.C_ARMED]:
                flavour.breached(self.autopilot, view, new, old, excess)
            for link in self.links[i]:
                self.streams[id(link)].next_due.pop(mavlink.MAVLINK_MSG_ID_FENCE_STATUS, None)

    def _receive(self, view, link, message, address):
        kind = message.get_type()
        view.stats[f"in {kind}"] += 1
        if kind == "SETUP_SIGNING":
            self._setup_signing(view, message)
            return
        view.source = (link, address)
        replies = self.autopilot.handle(view, message, self.streams[id(link)])
        if replies is None:
            view.stats["unhandled messages"] += 1
            return
        for reply in replies:
            link.send(reply, address if _is_addressed(reply) else None)

    def _setup_signing(self, view, message):
        """A ground station installs a signing key (MAVProxy ``signing setup``): accepted when
        the link has no key yet, or when the request itself was signed with the current key."""
        if message.target_system not in (0, view.system_id):
            return
        keyed = any(link.mav.signing.secret_key is not None for link in self.links[view.index])
        if self.signing_factory is None or (keyed and not message.get_signed()):
            view.stats["SETUP_SIGNING refused"] += 1
            return
        signing = self.signing_factory(bytes(message.secret_key))
        for link in self.links[view.index]:
            signing.setup(link)
        view.events.append((mavlink.MAV_SEVERITY_INFO, "Signing key installed"))

    def close(self):
        for vehicle_links in self.links:
            for link in vehicle_links:
                try:
                    self._selector.unregister(link.sock)
                except (KeyError, ValueError):
                    pass
                link.close()


def _is_addressed(message):
    """Replies meant for one peer (ACKs, pings, FTP) go to the sender's address only; the rest
    (PARAM_VALUE, requested messages) to every destination of the link, as PX4 does."""
    return message.get_type() in ("COMMAND_ACK", "PING", "TIMESYNC", "FILE_TRANSFER_PROTOCOL", "MISSION_COUNT",
                                  "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ITEM_INT", "MISSION_ITEM",
                                  "MISSION_ACK")
