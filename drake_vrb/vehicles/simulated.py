"""N simulated MAVLink quadrotors in one process, in one Drake diagram: what ``drake-vrb
vehicles`` runs.

::

    MavlinkVehicles ──setpoint──> OnboardController ──rotor_thrusts──> GroundedSwarmPlant
     (UDP links)  ^                       ^                                   │ state
                  └───────────────────────┴───────────────────────────────────┘

UDP ports follow PX4's multi-vehicle SITL (``px4-rc.mavlink``), shifted by ``base_port - 14540``
(:class:`PortLayout`): instance i has system id i + 1 and

* an API / offboard link (MAVSDK, drake-vrb): the vehicle listens on ``base_port + 40 + i``
  (14580 + i) and sends to ``base_port + i`` (14540 + i), except that instances above 9 all send
  to ``base_port + 9`` (14549), as PX4 does -- so a ground side must tell vehicles apart by
  system id, not only by port;
* a ground-station link (QGroundControl, MAVProxy): it listens on ``base_port + 4030 + i``
  (18570 + i) and sends to ``gcs_port`` (14550), where one station sees every vehicle.

Every socket is on 127.0.0.1 unless ``host`` names another address. The vehicles stand in a row
``spacing`` m apart along north (world +y), vehicle 0 at the world origin, whose geodetic point
is ``home``; each vehicle's local NED frame starts at its own spawn point. ``speedup`` K runs
the vehicles' clock (dynamics, timeouts) K times faster than the wall clock; telemetry rates
stay in wall-clock Hz.
"""

import dataclasses
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.environment.config import EnvironmentConfig, plant_model, resolve_environment
from drake_vrb.environment.wiring import add_environment, initialize_environment
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.mavlink.link import LOOPBACK, open_udp_link
from drake_vrb.quadrotor.params import QuadrotorParams
from drake_vrb.vehicles import commander as C
from drake_vrb.vehicles.airframe import GroundedSwarmPlant
from drake_vrb.vehicles.autopilots import AUTOPILOT_COMPONENT, AUTOPILOTS
from drake_vrb.vehicles.onboard_control import OnboardController
from drake_vrb.vehicles.vehicle_links import MavlinkVehicles

DEFAULT_HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home (Zurich)
PX4_BASE_PORT = 14540
PX4_GCS_PORT = 14550
MAX_API_INSTANCE_PORTS = 10  # PX4: instances above 9 share the last remote port
SYSTEM_ID_LIMIT = 250  # ids 1..250 (255 and up are ground stations' by convention)
VEHICLE_PERIOD = 1.0 / 128.0  # s, the airframes' and onboard controllers' step
VEHICLE_ALTITUDE = 1.5  # m, the flight altitude of the environment's gust length scales (a scenario's default)


@dataclasses.dataclass(frozen=True)
class PortLayout:
    """PX4's multi-vehicle SITL UDP ports, shifted by ``base_port - 14540``; ``gcs_port`` 0
    opens no ground-station links."""

    base_port: int = PX4_BASE_PORT
    gcs_port: int = PX4_GCS_PORT

    def api_local(self, i):
        return self.base_port + 40 + i

    def api_remote(self, i):
        return self.base_port + min(i, MAX_API_INSTANCE_PORTS - 1)

    def gcs_local(self, i):
        return self.base_port + 4030 + i

    def check(self, count):
        last = max(self.gcs_local(count - 1), self.api_local(count - 1), self.gcs_port)
        if not (0 < self.base_port and last < 65536 and 0 <= self.gcs_port < 65536):
            raise ValueError(f"--base-port {self.base_port}: the ports of {count} vehicles "
                             f"({self.base_port}..{last}) must lie in 1..65535")


def vehicle_environment(preset, params, period, count, seed=0, altitude=VEHICLE_ALTITUDE):
    """The resolved environment ``preset`` (``environment.presets``; ``seed``) for ``count``
    airframes of ``params`` (Drake's default quadrotor's figures) controlled every ``period``
    s; the gusts' length scales at ``altitude`` m. None for ``ideal``."""
    env, ideal = resolve_environment(EnvironmentConfig(preset=preset, seed=seed), "drake_default", params, altitude,
                                     period, count)
    return None if ideal else env


def spawn_positions(count, spacing):
    """``(N, 3)`` world positions of the spawn points: a row along north from the origin."""
    return np.c_[np.zeros(count), spacing * np.arange(count), np.zeros(count)]


class SimulatedVehicles:
    """N simulated PX4 or ArduPilot quadrotors with open UDP links (see module docstring).

    Args:
        count: N (1..250).
        autopilot: ``"px4"`` or ``"ardupilot"``.
        layout: PortLayout.
        home: ``(lat, lon, alt)`` of the world origin (vehicle 0's spawn point).
        spacing: m between spawn points.
        params: QuadrotorParams of the airframes.
        period: s (vehicle clock) of the plant and onboard controller updates.
        link_period: s between link reads and commander updates (a whole multiple of period).
        host: address every socket binds and sends to.
        signing: None or an object with ``setup(link)`` (MAVLink 2 signing on every link).
        signing_factory: ``key -> signing object`` for SETUP_SIGNING requests (None: refused).
        log_period: s between samples of the airframes' true states (for ``true_states``).
        parameters: ``{name: value}`` of autopilot parameters set at boot (e.g. COM_OF_LOSS_T).
        environment: None, or a resolved ``EnvironmentConfig`` (``vehicle_environment``) the
            airframes fly in: their true figures, aerodynamics, motors, wind and downwash, and
            the onboard controller and the telemetry see the estimated state.
    """

    def __init__(self, count, autopilot="px4", layout=PortLayout(), home=DEFAULT_HOME, spacing=2.0,
                 params=None, period=VEHICLE_PERIOD, link_period=1.0 / 64.0, host=LOOPBACK, signing=None,
                 signing_factory=None, log_period=1.0 / 32.0, parameters=None, environment=None):
        self.count = n = check_num_quads(count, "SimulatedVehicles count")
        if n > SYSTEM_ID_LIMIT:
            raise ValueError(f"--count {n}: at most {SYSTEM_ID_LIMIT} vehicles (MAVLink system ids 1..250)")
        if autopilot not in AUTOPILOTS:
            raise ValueError(f"--autopilot: expected one of {sorted(AUTOPILOTS)}, got {autopilot!r}")
        layout.check(n)
        self.layout, self.home, self.autopilot_name = layout, tuple(home), autopilot
        self.spacing = check_positive(spacing, "spacing")
        self.params = QuadrotorParams() if params is None else params
        self.system_ids = list(range(1, n + 1))
        self.spawn = spawn_positions(n, self.spacing)
        self.links = []
        try:
            for i, system_id in enumerate(self.system_ids):
                vehicle = [open_udp_link((host, layout.api_local(i)), (host, layout.api_remote(i)),
                                         system_id=system_id, component_id=AUTOPILOT_COMPONENT, signing=signing,
                                         purpose=f"vehicle {system_id} API link")]
                if layout.gcs_port:
                    vehicle.append(open_udp_link((host, layout.gcs_local(i)), (host, layout.gcs_port),
                                                 system_id=system_id, component_id=AUTOPILOT_COMPONENT,
                                                 signing=signing, purpose=f"vehicle {system_id} GCS link"))
                self.links.append(vehicle)
        except OSError:
            self._close_links()
            raise
        builder = DiagramBuilder()
        try:
            vehicles = MavlinkVehicles(
                AUTOPILOTS[autopilot](), self.system_ids, self.links, self.spawn, np.full(n, 0.5 * np.pi), self.home,
                link_period, signing_factory=signing_factory, parameters=parameters)
        except ValueError:
            self._close_links()
            raise
        self.vehicles = builder.AddNamedSystem("vehicles", vehicles)
        self.controller = builder.AddNamedSystem("onboard_controller", OnboardController(n, self.params, period))
        self.environment = environment
        model = None if environment is None else plant_model(environment, self.params, n)
        self.plant = builder.AddNamedSystem("airframes", GroundedSwarmPlant(
            n, self.params, period, self.spawn, np.full(n, 0.5 * np.pi), model=model))  # facing north (PX4's yaw 0)
        state_port = estimate_port = self.plant.get_state_output_port()
        if environment is not None:
            estimate_port = add_environment(builder, environment, n, self.params, period, self.plant, state_port,
                                            self.controller.get_rotor_thrusts_output_port())
        builder.Connect(self.vehicles.get_setpoint_output_port(), self.controller.get_setpoint_input_port())
        builder.Connect(estimate_port, self.controller.get_state_input_port())
        builder.Connect(estimate_port, self.vehicles.get_state_input_port())  # telemetry reports the estimate
        builder.Connect(self.controller.get_rotor_thrusts_output_port(), self.plant.get_rotor_thrusts_input_port())
        self.logger = LogVectorOutput(state_port, builder, log_period)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        if environment is not None:
            initialize_environment(self.diagram, self.context,
                                   self.plant.swarm_state(self.plant.GetMyContextFromRoot(self.context)))
        self._stop = False

    def port_lines(self):
        """One line per vehicle naming its system id and UDP ports."""
        lines = []
        for system_id, links in zip(self.system_ids, self.links):
            parts = [f"{name} udp {link.local_address[1]} -> {link.remote[1]}"
                     for name, link in zip(("API", "GCS"), links)]
            lines.append(f"vehicle {system_id} ({self.autopilot_name}): " + ", ".join(parts))
        return lines

    def stop(self):
        """Ask :meth:`run` to return (from another thread or a signal handler)."""
        self._stop = True

    def run(self, duration=None, speedup=1.0, chunk=0.05):
        """Simulate at ``speedup`` times real time until ``duration`` s of the vehicles' clock
        (None: until :meth:`stop` or Ctrl-C). Returns ``(simulated s, wall s)``."""
        speedup = check_positive(speedup, "speedup")
        self.simulator.set_target_realtime_rate(speedup)
        self.simulator.Initialize()
        wall_start = time.perf_counter()
        try:
            while not self._stop and (duration is None or self.context.get_time() < duration - 1e-9):
                end = self.context.get_time() + chunk * speedup
                self.simulator.AdvanceTo(end if duration is None else min(end, duration))
        except KeyboardInterrupt:
            pass
        return self.context.get_time(), time.perf_counter() - wall_start

    def true_states(self):
        """``(t (T,), states (T, N, 12))``: the airframes' simulated (true) states as logged."""
        log = self.logger.FindLog(self.context)
        return log.sample_times(), log.data().T.reshape(len(log.sample_times()), self.count, -1)

    def commander_rows(self):
        return self.vehicles.commander_rows(self.vehicles.GetMyContextFromRoot(self.context))

    def summary(self):
        """Per-vehicle state and traffic counters (for ``vehicles.json``)."""
        rows = self.commander_rows()
        fences = self.vehicles.fences(self.vehicles.GetMyContextFromRoot(self.context))
        controller_context = self.controller.GetMyContextFromRoot(self.context)
        out = {"autopilot": self.autopilot_name, "count": self.count, "home": list(self.home),
               "simulated_time": float(self.context.get_time()),
               "rotor_saturation_samples": self.controller.saturation_count(controller_context), "vehicles": []}
        for i, system_id in enumerate(self.system_ids):
            counters = [dataclasses.asdict(link.counters) for link in self.links[i]]
            out["vehicles"].append({
                "system_id": system_id, "spawn": self.spawn[i].tolist(),
                "armed": bool(rows[i, C.C_ARMED]), "mode": C.Mode(int(rows[i, C.C_MODE])).name,
                "failsafes": int(rows[i, C.C_FAILSAFES]), "target_timeouts": int(rows[i, C.C_TARGET_TIMEOUTS]),
                "fence_items": 0 if fences[i] is None else len(fences[i].items),
                "fence_breaches": int(rows[i, C.C_FENCE_COUNT]),
                "messages": dict(self.vehicles.stats[i]), "links": counters})
        return out

    def _close_links(self):
        for vehicle in self.links:
            for link in vehicle:
                link.close()

    def close(self):
        self.vehicles.close()
