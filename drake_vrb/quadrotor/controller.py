"""FlatnessController: flatness feed-forward + SE(3) feedback + rotor allocation for N quads.

One step = ``flatness.flat_to_reference`` -> ``se3.se3_control`` -> ``se3.allocate_rotors``,
vectorized over N (:func:`controller_step`, which runs
their component-major forms ``reference_rows`` -> ``se3_control_rows`` ->
``allocate_rotors_rows`` end to end: ``(k, N)`` arrays, one numpy call per component block).

Two modes:

* ``period=None`` (continuous): the output is computed from the inputs whenever it is
  evaluated (direct feedthrough). This is the form that Drake's ``Linearize`` uses
  (AutoDiffXd instance). How often the output gets evaluated depends on the integrator, so a
  count of clamped evaluations would be meaningless; pass ``saturation_sample_period`` to
  sample the clamp at a fixed rate in a discrete update (then it is a count of samples).
  The command is a cache entry shared by the output port and the sampler: paired with a
  discrete SwarmQuadrotorPlant of the same step, the sampler reads the evaluation the plant's
  step already made (no second controller evaluation).
* ``period=h`` (discrete, zero-order hold): a periodic discrete update at h computes the
  command and stores it in the state; the output port is that state (no direct feedthrough,
  so no algebraic loop). Before the first update (at t = 0) the held command is the hover
  input. Each update also adds the quads whose rotors were clamped to a per-quad counter
  held in discrete state, so the count is correct under the Simulator (including reruns
  from a copied context).

``DEFAULT_PERIOD`` = 1/128 s, chosen deliberately: an exact binary fraction (events line up
with 1/256 s and 1/512 s systems); the sampled hover loop
(drake_vrb.quadrotor.linearization.sampled_closed_loop_eigenvalues, exact ZOH discretization) is stable up
to 1/32 s and unstable at 1/16 s, and at 1/128 s its slowest mode decays at 2.200 1/s, the
continuous loop's at 2.209 1/s; the aggressive figure-eight of tests/quadrotor/test_controller.py
is tracked to 1.1 mm RMS (0.5 mm at 1/256 s, 0.08 mm continuous). Going from 1/256 s to 1/128 s
doubles the simulation speed of the whole swarm (benchmarks/bench_flight_core.py). Use
1/256 s for more margin.
"""

import dataclasses
import math

import numpy as np
from pydrake.autodiffutils import AutoDiffXd
from pydrake.common.value import AbstractValue
from pydrake.examples import QuadrotorPlant
from pydrake.systems.framework import LeafSystem_, ValueProducer
from pydrake.systems.primitives import Demultiplexer, Multiplexer
from pydrake.systems.scalar_conversion import TemplateSystem

from drake_vrb.math import compiled
from drake_vrb.math.checks import check_num_quads
from drake_vrb.math.layouts import FLAT_SIZE, JET_SIZE, ROTOR_COUNT, STATE_SIZE
from drake_vrb.math.ports import vector_view
from drake_vrb.quadrotor import kernels
from drake_vrb.quadrotor.flatness import ACCELERATION_ROWS, MIN_SPECIFIC_THRUST, reference_rows
from drake_vrb.quadrotor.params import QuadrotorParams, torque_constants
from drake_vrb.quadrotor.se3 import (
    ControllerGains,
    allocate_rotors_rows,
    allocation_inverse,
    gain_columns,
    se3_control_rows,
)

# A reference whose vertical specific thrust a_z + g falls below this fraction of g nears free
# fall (the thrust direction, hence the attitude, is ill-defined; below 0 it flips): counted.
WEAK_THRUST_FRACTION = 0.2


class FlightFault(RuntimeError):
    """The flight cannot go on: a non-finite command or a reference the quads cannot fly."""


def controller_step(flat, state, params, gains):
    """One controller evaluation for N quads.

    Args:
        flat: ``(N, 5, 4)`` flat-output jets (float).
        state: ``(N, 12)`` Drake states (float, or AutoDiffXd object array).
        params: QuadrotorParams; gains: ControllerGains.
    Returns:
        rotor_thrusts ``(N, 4)`` (clamped; a transposed view), clamped ``(N,)`` bool, weak
        ``(N,)`` bool: references with ``a_z + g < WEAK_THRUST_FRACTION g``.
    Raises:
        FlightFault: a quad in free fall (attitude undefined) or a non-finite command, naming
            the quads and the cause.

    Equal to ``allocate_rotors(se3_control(state, flat_to_reference(flat, params), params,
    gains), params)`` (tests/quadrotor/test_controller.py), but stays component-major from end to end:
    the reference is never converted to the quad-major FlatReference and back.
    """
    try:
        ref = reference_rows(flat, params)
    except ValueError as error:  # free fall or a horizontal body z axis: no attitude to fly
        raise FlightFault(f"FlatnessController: {error}") from None
    vertical = ref.flat[ACCELERATION_ROWS][2] + params.gravity
    weak = vertical < WEAK_THRUST_FRACTION * params.gravity
    wrench = se3_control_rows(np.asarray(state).T, ref.position, ref.velocity, ref.acceleration,
                              ref.axes, ref.rates, params, gains)
    rotor_thrusts, clamped = allocate_rotors_rows(wrench, params)
    if rotor_thrusts.dtype != object and not np.isfinite(rotor_thrusts.sum()):
        bad = np.flatnonzero(~np.isfinite(rotor_thrusts).all(axis=0))
        state_bad = ~np.isfinite(np.asarray(state, dtype=float)[bad]).all(axis=1)
        cause = ("their state is not finite (the flight diverged)" if state_bad.all()
                 else "the SE(3) feedback is not finite for a finite state and reference")
        raise FlightFault(f"FlatnessController: non-finite rotor command for quads {bad[:10].tolist()}: {cause}")
    return rotor_thrusts.T, clamped, weak


def controller_step_compiled(flat, state, params, gains):
    """:func:`controller_step` by the compiled kernel (``quadrotor.kernels.controller_kernel``)
    when the kernels are enabled (``drake_vrb.math.compiled``) and the inertia is diagonal, else
    by :func:`controller_step`. ``flat`` ``(N, 5, 4)`` or ``(N, 20)``, ``state`` ``(N, 12)``,
    floats. Returns ``(rotor_thrusts (N, 4), clamped (N,), weak (N,))``; raises as
    controller_step does (a failing kernel step is redone by it, which names the cause)."""
    inertia, gyro = torque_constants(params)
    n = state.shape[0]
    if not compiled.ENABLED or gyro is None:
        return controller_step(np.reshape(flat, (n, JET_SIZE, 4)), state, params, gains)
    flat = np.ascontiguousarray(np.reshape(flat, (n, FLAT_SIZE)), dtype=float)
    state = np.ascontiguousarray(state, dtype=float)
    if not math.isfinite(flat.sum()):  # the numpy path names the quads
        return controller_step(flat.reshape(n, JET_SIZE, 4), state, params, gains)
    kp, kv, kR, kw = gain_columns(gains)[..., 0]
    rotor_thrusts = np.empty((n, ROTOR_COUNT))
    clamped = np.empty(n, dtype=bool)
    status, _ = kernels.controller_kernel(
        flat, state, float(params.mass), float(params.gravity), inertia[:, 0], gyro[:, 0], kp, kv, kR, kw,
        allocation_inverse(params), float(params.max_rotor_thrust), MIN_SPECIFIC_THRUST, rotor_thrusts, clamped)
    if status != kernels.OK or not math.isfinite(rotor_thrusts.sum()):
        return controller_step(flat.reshape(n, JET_SIZE, 4), state, params, gains)
    weak = flat.reshape(n, JET_SIZE, 4)[:, 2, 2] + params.gravity < WEAK_THRUST_FRACTION * params.gravity
    return rotor_thrusts, clamped, weak


def _scalar_reference(values):
    """The flat reference: floats, or AutoDiffXd (derivatives with respect to the reference,
    as ``Linearize`` asks for with the reference as its input)."""
    if values.dtype != object or isinstance(values.flat[0], AutoDiffXd):
        return values
    raise NotImplementedError(f"FlatnessController: unsupported scalar type {type(values.flat[0])}")


@TemplateSystem.define("FlatnessController_", T_list=[float, AutoDiffXd])
def FlatnessController_(T):

    class Impl(LeafSystem_[T]):
        """Flatness-based SE(3) controller for N quads (see module docstring).

        .. pydrake_system::

            name: FlatnessController
            input_ports:
            - flat_reference
            - state
            output_ports:
            - rotor_thrusts

        ``flat_reference`` (20N): the ``(N, 5, 4)`` flat-output jets, derivative order 0..4
        of ``[x, y, z, yaw]`` (world, m and rad), C order. ``state`` (12N): ``(N, 12)`` Drake
        QuadrotorPlant states. ``rotor_thrusts`` (4N): ``(N, 4)`` Drake rotor inputs,
        clamped to ``[0, max_rotor_thrust]`` (every clamp counted).

        Args:
            num_quads: N >= 1.
            params: QuadrotorParams (default Drake's QuadrotorPlant defaults).
            gains: ControllerGains (default ``ControllerGains()``).
            period: None (continuous, direct feedthrough) or the zero-order-hold period in s.
            saturation_sample_period: continuous mode only: sample the rotor clamp at this
                period into the saturation counter (None: no counting).
        """

        def _construct(self, num_quads, params=None, gains=None, period=None,
                       saturation_sample_period=None, converter=None):
            LeafSystem_[T].__init__(self, converter)
            num_quads = check_num_quads(num_quads, "FlatnessController")
            params = QuadrotorParams.drake_default() if params is None else params
            gains = ControllerGains() if gains is None else gains
            if not isinstance(params, QuadrotorParams):
                raise TypeError(f"FlatnessController params: expected QuadrotorParams, got {type(params).__name__}")
            if not isinstance(gains, ControllerGains):
                raise TypeError(f"FlatnessController gains: expected ControllerGains, got {type(gains).__name__}")
            gains = dataclasses.replace(gains)  # validates, and a private copy
            for name, value in (("period", period), ("saturation_sample_period", saturation_sample_period)):
                if value is not None and not (np.isfinite(value) and value > 0):
                    raise ValueError(f"FlatnessController {name}: expected None or a positive number, got {value!r}")
            if period is not None and saturation_sample_period is not None:
                raise ValueError("FlatnessController saturation_sample_period: only for the continuous "
                                 "mode (period=None); the discrete mode counts at every update")
            self.num_quads = n = int(num_quads)
            self.params, self.gains = params, gains
            self.period = None if period is None else float(period)
            self.saturation_sample_period = (None if saturation_sample_period is None
                                             else float(saturation_sample_period))
            self._flat_port = self.DeclareVectorInputPort("flat_reference", FLAT_SIZE * n)
            self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
            hover = np.full(ROTOR_COUNT * n, params.hover_rotor_thrust)
            self._count_index = None
            if self.period is None:
                # One cached evaluation serves both the output port and the saturation
                # sampler, so counting at the plant's step rate costs no second evaluation.
                self._command_cache = self.DeclareCacheEntry(
                    "rotor command, clamp and weak-thrust flags",
                    ValueProducer(allocate=lambda: AbstractValue.Make(
                        (hover, np.zeros(n, bool), np.zeros(n, bool))), calc=self._calc_command),
                    {self._flat_port.ticket(), self._state_port.ticket()})
                self._output_port = self.DeclareVectorOutputPort(
                    "rotor_thrusts", ROTOR_COUNT * n, self._calc_output,
                    {self._command_cache.ticket()})
                if self.saturation_sample_period is not None:
                    self._count_index = self.DeclareDiscreteState(n)
                    self._weak_index = self.DeclareDiscreteState(n)
                    self.DeclarePeriodicDiscreteUpdateEvent(
                        self.saturation_sample_period, 0.0, self._sample_saturation)
            else:
                self._command_index = self.DeclareDiscreteState(hover)
                self._count_index = self.DeclareDiscreteState(n)
                self._weak_index = self.DeclareDiscreteState(n)
                self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
                self._output_port = self.DeclareStateOutputPort("rotor_thrusts", self._command_index)

        def _construct_copy(self, other, converter=None):
            Impl._construct(self, other.num_quads, other.params, other.gains, other.period,
                            other.saturation_sample_period, converter=converter)

        def _step(self, context):
            flat = _scalar_reference(vector_view(self._flat_port, context))
            state = vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE)
            try:
                if state.dtype == object:
                    return controller_step(flat.reshape(self.num_quads, JET_SIZE, 4), state, self.params, self.gains)
                return controller_step_compiled(flat, state, self.params, self.gains)
            except FlightFault as fault:
                raise FlightFault(f"at t = {context.get_time():.4f} s: {fault}") from None

        def _calc_command(self, context, value):
            rotor_thrusts, clamped, weak = self._step(context)
            value.set_value((rotor_thrusts.reshape(-1), clamped, weak))

        def _calc_output(self, context, output):
            output.SetFromVector(self._command_cache.Eval(context)[0])

        def _update(self, context, discrete_state):
            rotor_thrusts, clamped, weak = self._step(context)
            discrete_state.get_mutable_vector(self._command_index).SetFromVector(
                rotor_thrusts.reshape(-1))
            self._add_counts(context, discrete_state, clamped, weak)

        def _sample_saturation(self, context, discrete_state):
            _, clamped, weak = self._command_cache.Eval(context)
            self._add_counts(context, discrete_state, clamped, weak)

        def _add_counts(self, context, discrete_state, clamped, weak):
            for index, flags in ((self._count_index, clamped), (self._weak_index, weak)):
                if flags.any():
                    counts = context.get_discrete_state(index).value()
                    discrete_state.get_mutable_vector(index).SetFromVector(counts + flags)

        def get_flat_reference_input_port(self):
            return self._flat_port

        def get_state_input_port(self):
            return self._state_port

        def get_rotor_thrusts_output_port(self):
            return self._output_port

        def clamped_steps(self, context):
            """``(N,)`` number of updates (samples) at which each quad's rotors were clamped."""
            if self._count_index is None:
                raise RuntimeError("FlatnessController: saturation is not counted in continuous mode "
                                   "unless saturation_sample_period is given")
            return np.asarray(context.get_discrete_state(self._count_index).value()).astype(int)

        def saturation_count(self, context):
            """Total (quad, update) samples with clamped rotors."""
            return int(self.clamped_steps(context).sum())

        def weak_thrust_count(self, context):
            """Total (quad, update) samples whose reference neared free fall (``a_z + g`` below
            ``WEAK_THRUST_FRACTION g``; the safety layer keeps references away from it)."""
            self.clamped_steps(context)  # raises where nothing is counted
            return int(np.asarray(context.get_discrete_state(self._weak_index).value()).sum())

    return Impl


FlatnessController = FlatnessController_[None]


def connect_drake_plants(builder, controller, num_quads=None, params=None):
    """Close the loop of ``controller`` with N of Drake's own ``QuadrotorPlant``s.

    Adds N ``QuadrotorPlant(m, L, I, kF, kM)``, a Demultiplexer splitting ``rotor_thrusts``
    (4N) into the plants' inputs and a Multiplexer stacking their states (12N, quad-major)
    into the controller's ``state`` input. The ``flat_reference`` input is left to the caller.

    Returns:
        (state_port, plants): the Multiplexer's output port (12N) and the list of plants
        (set each plant's initial state in its subsystem context).
    """
    num_quads = controller.num_quads if num_quads is None else int(num_quads)
    params = controller.params if params is None else params
    if num_quads != controller.num_quads:
        raise ValueError(f"connect_drake_plants num_quads: {num_quads} != controller's {controller.num_quads}")
    demux = builder.AddSystem(Demultiplexer(ROTOR_COUNT * num_quads, ROTOR_COUNT))
    mux = builder.AddSystem(Multiplexer([STATE_SIZE] * num_quads))
    builder.Connect(controller.get_rotor_thrusts_output_port(), demux.get_input_port(0))
    plants = []
    for i in range(num_quads):
        plant = builder.AddSystem(QuadrotorPlant(params.mass, params.arm_length, params.inertia_matrix,
                                                 params.force_constant, params.moment_constant))
        plant.set_name(f"drake_quadrotor_{i}")
        builder.Connect(demux.get_output_port(i), plant.get_input_port(0))
        builder.Connect(plant.get_output_port(0), mux.get_input_port(i))
        plants.append(plant)
    builder.Connect(mux.get_output_port(0), controller.get_state_input_port())
    return mux.get_output_port(0), plants


class FlatTrajectorySource(LeafSystem_[float]):
    """Source of ``flat_reference`` (20N) from an analytic jet function of time.

    .. pydrake_system::

        name: FlatTrajectorySource
        output_ports:
        - flat_reference

    ``jet_function(t) -> (N, 5, 4)`` is evaluated at the context time whenever the output is
    evaluated, so a continuous controller sees the exact reference at every integrator stage
    (e.g. sums of sinusoids, whose derivatives are exact).
    """

    def __init__(self, num_quads, jet_function):
        super().__init__()
        self.num_quads = check_num_quads(num_quads, "FlatTrajectorySource")
        self._jet_function = jet_function
        self._output_port = self.DeclareVectorOutputPort(
            "flat_reference", FLAT_SIZE * self.num_quads, self._calc)

    def get_flat_reference_output_port(self):
        return self._output_port

    def _calc(self, context, output):
        flat = np.asarray(self._jet_function(context.get_time()), dtype=float)
        if flat.shape != (self.num_quads, JET_SIZE, 4):
            raise ValueError(f"FlatTrajectorySource: jet_function returned shape {flat.shape}, "
                             f"expected ({self.num_quads}, 5, 4)")
        output.SetFromVector(flat.reshape(-1))
