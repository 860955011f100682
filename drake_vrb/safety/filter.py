"""``SafetyFilter``: the safety layer between the VRB composer and the controller.

Whatever the operator, the formation planner and the fields ask for (the *nominal* flat
reference), the references handed to the controller keep, at every tick,

(a) every pair at least the formation library's safety diameter D apart (in the metric
    diag(1, 1, 1/gamma): with ``downwash_ratio`` gamma > 1 an ellipsoid taller than wide),
(b) every quad at least ``margin`` (its body radius + ``obstacle_margin``) outside every
    cylinder,
(c) their accelerations inside a box the quads can fly (tilt and thrust limits), and stay one
    C4 trajectory with exact derivatives 0..4.

How: braking certificates (:mod:`drake_vrb.safety.braking`, :mod:`drake_vrb.safety.certificates`).
Braking to a stop is always safe among static cylinders and between quads that both brake; the
filter keeps, for every cylinder near a quad and every close pair, a direction along which
braking from the current reference stays safe forever (an exact, one-sided test), and brakes
only along those directions when the nominal would lose them (:mod:`drake_vrb.safety.step`).
Quads slide round cylinders and each other; once clear they re-join their nominal smoothly, and
in free space the reference IS the nominal, bit for bit. When the swarm cannot follow, the
``speed_scale`` output slows the VRB (safety wins: the VRB is slowed, never the other way round).

The guarantee is about references: the flown quads stay within their tracking error of them,
so D and the margin include a tracking allowance (D = 0.6 m vs 0.45 m contact for the default
quad; margin = body radius + 0.1 m).
"""

import dataclasses
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem, ValueProducer

from drake_vrb.geometry.movers import MovingRowInputs
from drake_vrb.geometry.shapes import ShapeTable
from drake_vrb.geometry.world import as_world
from drake_vrb.math.checks import check_non_negative, check_num_quads, check_positive
from drake_vrb.math.layouts import FLAT_OUTPUTS, FLAT_SIZE, FLAT_YAW, JET_SIZE
from drake_vrb.math.ports import vector_view
from drake_vrb.safety.braking import brake_design
from drake_vrb.safety.step import MODE_BRAKE, MODE_SLIDE, SafetyConstants, filter_step

# Entries of the safety_status output.
STATUS_NAMES = ("sliding", "braking", "deviation", "speed_scale", "intervening_ticks",
                "slide_quad_ticks", "brake_quad_ticks", "acceleration_brakes", "largest_deviation",
                "min_obstacle_certificate", "min_pair_certificate", "violations", "ticks", "mover_lost")
STATUS = {name: k for k, name in enumerate(STATUS_NAMES)}
# Peak deceleration of the brake from cruise at v, over brake_rate v: (27 / 6) e^-3 (at t = 3 / omega).
BRAKE_PEAK = 4.5 * math.exp(-3.0)


@dataclasses.dataclass
class SafetyParams:
    """The safety layer's settings (scenario key ``safety``; SI units, angles in degrees).

    Attributes:
        enabled: put the SafetyFilter between the composer and the controller.
        obstacle_margin: m kept between a quad's body (its radius) and a cylinder surface.
        downwash_ratio: gamma >= 1: the separation ellipsoid is gamma times taller than wide
            (quads stacked vertically disturb each other well beyond their radius; about 3 for
            a Crazyflie-class quad).
        brake_rate: 1/s, the brake's poles (stops from v in 4 v / brake_rate metres).
        rejoin_rate: 1/s, the poles of the chain that brings a deviated reference back.
        rejoin_error: m, the largest position error that chain is shown.
        rejoin_speed: m/s, how much faster than its nominal a deviated reference catches up.
        slow_onset: m; a deviation up to this (a quad flowing round a cylinder) leaves the VRB's
            speed alone.
        slow_distance: m of deviation beyond slow_onset over which the VRB speed scale falls
            from 1 to 0.
        max_tilt: degrees, the horizontal acceleration limit is g tan(max_tilt).
        thrust_use: share of the thrust above hover the vertical acceleration may use.
        descent: the downward acceleration limit, as a share of g.
        mover_horizon: s over which a moving obstacle's reach is certified against (0, the
            default: 10 / brake_rate, by when a braked reference has shed 99 % of its speed).
        tube: keep the tracking tube of the environment (``safety.tube``): the references at
            least ``2 R + 2 rho`` apart and ``R + rho`` off obstacles, the formations scaled
            to fit (``formation_scale``); false keeps only the diameter and obstacle_margin.
    """

    enabled: bool = True
    obstacle_margin: float = 0.1
    downwash_ratio: float = 1.0
    brake_rate: float = 8.0
    rejoin_rate: float = 3.0
    rejoin_error: float = 0.5
    rejoin_speed: float = 1.0
    slow_onset: float = 1.0
    slow_distance: float = 2.0
    max_tilt: float = 35.0
    thrust_use: float = 0.6
    descent: float = 0.6
    mover_horizon: float = 0.0
    tube: bool = True

    def __post_init__(self):
        for name in ("obstacle_margin", "brake_rate", "rejoin_rate", "rejoin_error", "rejoin_speed",
                     "slow_distance", "max_tilt", "thrust_use", "descent"):
            check_positive(getattr(self, name), f"SafetyParams.{name}")
        check_non_negative(self.slow_onset, "SafetyParams.slow_onset")
        check_non_negative(self.mover_horizon, "SafetyParams.mover_horizon")
        if not self.downwash_ratio >= 1.0:
            raise ValueError(f"SafetyParams.downwash_ratio: expected a number >= 1, got {self.downwash_ratio!r}")
        if not self.max_tilt < 80.0:
            raise ValueError(f"SafetyParams.max_tilt: expected degrees below 80, got {self.max_tilt!r}")
        if not (self.thrust_use < 1.0 and self.descent < 1.0):
            raise ValueError("SafetyParams.thrust_use, descent: expected shares below 1")

    def certifiable_speed(self, params):
        """m/s: the fastest horizontal speed from which the brake stops inside the acceleration
        box (its peak deceleration from cruise is ``BRAKE_PEAK brake_rate v``)."""
        return self.acceleration_box(params)[0] / (BRAKE_PEAK * self.brake_rate)

    def acceleration_box(self, params):
        """``(horizontal, up, down)`` m/s^2 for QuadrotorParams ``params``; raises ValueError when
        the quad cannot fly the box's corner (full horizontal and full upward acceleration)."""
        g = params.gravity
        thrust_to_weight = 4.0 * params.force_constant * params.max_rotor_thrust / (params.mass * g)
        horizontal = g * math.tan(math.radians(self.max_tilt))
        up = self.thrust_use * (thrust_to_weight - 1.0) * g
        down = self.descent * g
        if math.hypot(horizontal, g + up) > thrust_to_weight * g:
            raise ValueError(f"SafetyParams: max_tilt {self.max_tilt} deg with thrust_use {self.thrust_use} "
                             f"needs thrust-to-weight {math.hypot(horizontal, g + up) / g:.2f}; the quad "
                             f"has {thrust_to_weight:.2f} (lower max_tilt or thrust_use)")
        return horizontal, up, down


def safety_constants(settings, params, separation, period, margin=None):
    """The :class:`SafetyConstants` of SafetyParams ``settings`` for QuadrotorParams ``params``, the
    safety diameter ``separation`` (m) and the tick ``period`` (s); ``margin`` overrides the
    cylinder margin (default: body radius + obstacle_margin)."""
    horizontal, up, down = settings.acceleration_box(params)
    return SafetyConstants(
        brake=brake_design(float(settings.brake_rate), float(period), float(settings.rejoin_rate)),
        period=float(period), separation=float(separation),
        metric=np.array([1.0, 1.0, 1.0 / settings.downwash_ratio]),
        margin=float(params.radius + settings.obstacle_margin if margin is None else margin),
        accel_horizontal=horizontal, accel_up=up, accel_down=down,
        rejoin_error=settings.rejoin_error, rejoin_speed=settings.rejoin_speed,
        slow_onset=settings.slow_onset, slow_distance=settings.slow_distance,
        mover_horizon=float(settings.mover_horizon or 10.0 / settings.brake_rate))


@dataclasses.dataclass(frozen=True)
class FilterState:
    """The filter's abstract state: the output ``x`` and nominal ``nominal`` jets
    ``(N, 5, 3)`` of the tick at ``time`` (s), the nominal yaw jets ``(N, 5)``, the step's memory
    and the running ``status`` (STATUS_NAMES). Replaced, never mutated, so sharing it is safe."""

    time: float
    x: np.ndarray
    nominal: np.ndarray
    yaw: np.ndarray
    memory: dict
    status: np.ndarray

    def __deepcopy__(self, memo):
        return self  # immutable: Drake copies abstract state at every unrestricted update


def _initial_status():
    status = np.zeros(len(STATUS_NAMES))
    status[STATUS["speed_scale"]] = 1.0
    status[[STATUS["min_obstacle_certificate"], STATUS["min_pair_certificate"]]] = np.inf
    return status


class SafetyFilter(LeafSystem):
    """The safety layer (module docstring) for N quads.

    .. pydrake_system::

        name: SafetyFilter
        input_ports:
        - nominal_reference
        - obstacle_motion (with moving obstacles)
        - obstacle_status (with moving obstacles)
        - cooperative (optional)
        output_ports:
        - flat_reference
        - speed_scale
        - safety_status

    ``nominal_reference`` (20N): the ``(N, 5, 4)`` flat outputs ``[x, y, z, yaw]`` (world, m and
    rad; derivative order 0..4) the composer makes. ``flat_reference`` (20N): the same layout,
    safe; yaw passes through. ``speed_scale`` (1): in [0, 1], for the VRB source's commanded
    velocity. ``safety_status`` (14): STATUS_NAMES -- quads sliding and braking now, the
    largest deviation now (m), the speed scale, then running totals: ticks with any
    intervention, slide and brake quad-ticks, acceleration brakes, the largest deviation so
    far (m), the smallest obstacle and pair certificates (m, >= 0), violations (0), ticks, and
    (quad, mover) entries a moving obstacle came too close to certify.

    With moving obstacles (the World's movers and keep-outs), ``obstacle_motion`` (12 M) and
    ``obstacle_status`` (4 M) (``geometry.movers.MovingObstacles``' layout) place their table
    rows every tick: each shape swept over what it can reach within ``mover_horizon`` plus its
    age (``geometry.movers.place_moving_rows``). ``cooperative`` (N, optional: all when
    unconnected) marks the quads the layer certifies; a failed one (0, ``faults.detection``)
    has its reference braked to a stop where it was (no jump to its nominal: a false alarm then
    holds smoothly) and is, for the others, the keep-out its detector places (the layer's memory
    starts afresh when the set changes, as at the first tick).

    One step per ``period`` (:func:`~drake_vrb.safety.step.filter_step`), computed in a
    cache entry from the stored state of the last tick and the nominal of this one, and stored
    by an unrestricted update at the tick. The outputs give the stored state until the next tick
    and that tick's step from its time on, so whoever reads them at a tick -- the controller's
    and the plant's updates, the loggers and the visualizer, which publish before that tick's
    updates -- sees the same reference, aligned with the plant's state. At initialization the
    filter starts on the nominal (the swarm is at rest in its initial formation).
    """

    def __init__(self, num_quads, constants, obstacles=None):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "SafetyFilter")
        self.constants = constants
        # a ShapeTable, a World (its table) or vertical cylinders (K, 3)
        world = None if isinstance(obstacles, ShapeTable) else as_world(obstacles)
        self.shapes = obstacles if world is None else world.table
        self._nominal_port = self.DeclareVectorInputPort("nominal_reference", FLAT_SIZE * n)
        self._movers = MovingRowInputs(self, self.shapes, [] if world is None else world.moving,
                                       0 if world is None else world.first_mover, constants.mover_horizon,
                                       constants.period)
        self._cooperative_port = self.DeclareVectorInputPort("cooperative", n)
        zeros = np.zeros((n, JET_SIZE, 3))
        self._state_index = self.DeclareAbstractState(AbstractValue.Make(
            FilterState(0.0, zeros, zeros, np.zeros((n, JET_SIZE)), None, _initial_status())))
        state_ticket = self.abstract_state_ticket(self._state_index)
        tickets = {state_ticket, self._nominal_port.ticket(), self._cooperative_port.ticket()} | self._movers.tickets()
        self._step_cache = self.DeclareCacheEntry(
            "the next tick's step", ValueProducer(allocate=lambda: AbstractValue.Make(None), calc=self._calc_step),
            tickets)
        self.DeclareInitializationUnrestrictedUpdateEvent(self._initialize)
        self.DeclarePeriodicUnrestrictedUpdateEvent(constants.period, 0.0, self._update)
        ticket = {state_ticket, self._nominal_port.ticket(), self.time_ticket()}
        self._flat_port = self.DeclareVectorOutputPort(
            "flat_reference", FLAT_SIZE * n, self._calc_flat_reference, prerequisites_of_calc=ticket)
        self._scale_port = self.DeclareVectorOutputPort(
            "speed_scale", 1, self._calc_speed_scale, prerequisites_of_calc=ticket)
        self._status_port = self.DeclareVectorOutputPort(
            "safety_status", len(STATUS_NAMES), self._calc_status, prerequisites_of_calc=ticket)

    def get_nominal_reference_input_port(self):
        return self._nominal_port

    def get_obstacle_motion_input_port(self):
        return self._movers.motion_port

    def get_obstacle_status_input_port(self):
        return self._movers.status_port

    def get_cooperative_input_port(self):
        return self._cooperative_port

    def shapes_at(self, context):
        """The ShapeTable of this tick: the moving rows placed from the inputs."""
        return self._movers.table(context)

    def get_flat_reference_output_port(self):
        return self._flat_port

    def get_speed_scale_output_port(self):
        return self._scale_port

    def get_safety_status_output_port(self):
        return self._status_port

    def filter_state(self, context):
        """The FilterState of the tick at the context's time (computing it if that tick's
        update has not run yet)."""
        stored = context.get_abstract_state(self._state_index).get_value()
        if context.get_time() < stored.time + 0.5 * self.constants.period:
            return stored
        return self._step_cache.Eval(context)

    def _nominal(self, context):
        # (copies of the cached value, not Eval's entry-by-entry conversion: the step may keep
        # them; contiguous, as the kernels take them)
        flat = vector_view(self._nominal_port, context).reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS)
        return np.ascontiguousarray(flat[:, :, :3]), flat[:, :, FLAT_YAW].copy()

    def _initialize(self, context, state):
        nominal, yaw = self._nominal(context)
        state.get_mutable_abstract_state(self._state_index).set_value(
            FilterState(context.get_time(), nominal.copy(), nominal.copy(), yaw.copy(), None, _initial_status()))
        return EventStatus.Succeeded()

    def _calc_step(self, context, value):
        old = context.get_abstract_state(self._state_index).get_value()
        nominal, yaw = self._nominal(context)
        shapes = self.shapes_at(context)
        active = (self._cooperative_port.Eval(context) > 0.5 if self._cooperative_port.HasValue(context)
                  else np.ones(self.num_quads, bool))
        before = None if old.memory is None else old.memory.get("active")
        memory = old.memory if np.array_equal(active, np.ones_like(active) if before is None else before) else None
        if active.all():
            x, mode, stats, memory = filter_step(old.x, old.nominal, nominal, shapes, self.constants, memory)
        else:   # the healthy quads only; a quad taken for failed brakes to a stop where its reference
            # is (a real failure follows nothing; a false alarm, or a lost link that comes back,
            # then holds smoothly, with no jump to a nominal it may have been held far from)
            x, mode = np.matmul(self.constants.brake.phi_brake, old.x), np.zeros(self.num_quads, int)
            yaw[~active] = old.yaw[~active] @ self.constants.brake.phi_brake.T
            x[active], mode[active], stats, memory = filter_step(old.x[active], old.nominal[active], nominal[active],
                                                                 shapes, self.constants, memory)
            memory = dict(memory, active=active)
        status = old.status.copy()
        sliding, braking = int((mode == MODE_SLIDE).sum()), int((mode == MODE_BRAKE).sum())
        status[STATUS["sliding"]], status[STATUS["braking"]] = sliding, braking
        status[STATUS["deviation"]] = stats["max_deviation"]
        status[STATUS["speed_scale"]] = stats["speed_scale"]
        status[STATUS["intervening_ticks"]] += sliding + braking > 0
        status[STATUS["slide_quad_ticks"]] += sliding
        status[STATUS["brake_quad_ticks"]] += braking
        status[STATUS["acceleration_brakes"]] += stats["accel_brakes"]
        status[STATUS["largest_deviation"]] = max(status[STATUS["largest_deviation"]], stats["max_deviation"])
        for name in ("min_obstacle_certificate", "min_pair_certificate"):
            status[STATUS[name]] = min(status[STATUS[name]], stats[name])
        status[STATUS["violations"]] += stats["entry_violations"] + stats["unresolved"] + stats["accel_unresolved"]
        status[STATUS["ticks"]] += 1
        status[STATUS["mover_lost"]] += stats.get("mover_lost", 0)
        value.set_value(FilterState(old.time + self.constants.period, x, nominal.copy(), yaw.copy(), memory, status))

    def _update(self, context, state):
        state.get_mutable_abstract_state(self._state_index).set_value(self.filter_state(context))
        return EventStatus.Succeeded()

    def _calc_flat_reference(self, context, output):
        s = self.filter_state(context)
        out = output.get_mutable_value().reshape(self.num_quads, JET_SIZE, FLAT_OUTPUTS)
        out[:, :, :3] = s.x
        out[:, :, FLAT_YAW] = s.yaw

    def _calc_speed_scale(self, context, output):
        output.SetAtIndex(0, self.filter_state(context).status[STATUS["speed_scale"]])

    def _calc_status(self, context, output):
        output.SetFromVector(self.filter_state(context).status)
