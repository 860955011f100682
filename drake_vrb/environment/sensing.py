"""What the controller knows of the quads: an estimate of the state with noise, a sample rate
and a latency, from two sources.

* The **position fix** (motion capture, GNSS): position only, sampled every ``period``, seen
  ``latency`` later. Either *held* -- the estimate is the fix itself, held until the next one
  arrives (motion capture fed to the controller: its latency and its sample hold are seen in
  flight) -- or *predicted* -- the estimator carries the position between fixes and across the
  latency with the inertial sensors (as PX4's EKF2 does for GNSS with its delayed fusion), so
  the estimate is the true position plus the error of the latest fix that has arrived.
* The **onboard estimate** (inertial sensors and the onboard filter): velocity, attitude and
  Euler-angle rates at every control tick, ``latency`` late.

Each fix's error is white noise (``noise``) plus a first-order Gauss-Markov drift (``drift``,
correlation time ``drift_time``: ``d_k = phi d_(k-1) + sqrt(1 - phi^2) drift w_k``,
``phi = exp(-period / drift_time)``, started stationary), which is how GNSS errors wander.

Timing, on the control grid of period h (every period and latency a whole number of ticks;
a period shorter than h samples at every tick, which is all the controller can read): the
measurement of tick k is built at tick k from the true state and, at a fix, that fix's
standard normal samples; the estimate at tick k uses the measurement of tick
``k - latency / h`` (with latency 0 the output is direct feedthrough of ``state``). The noise
of fix j is a seeded function of j (``noise.NoiseStream``), so a seed reproduces a run.
"""

import dataclasses
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.environment.noise import NoiseStream
from drake_vrb.math.checks import check_num_quads, check_positive
from drake_vrb.math.layouts import STATE_SIZE
from drake_vrb.math.ports import vector_view

# State components each source estimates (Drake's quadrotor state layout).
POSITION_COMPONENTS = (0, 1, 2)
ONBOARD_COMPONENTS = (3, 4, 5, 6, 7, 8, 9, 10, 11)  # attitude, velocity, Euler-angle rates


@dataclasses.dataclass(frozen=True)
class Channel:
    """One source of the estimate (module docstring), in control ticks.

    Attributes:
        components: state indices it estimates.
        sample_ticks: control ticks between fixes (>= 1).
        delay_ticks: control ticks from a fix to its use (>= 0).
        noise, drift: ``(len(components),)`` standard deviations of the white error and of
            the drift (the components' units).
        drift_time: s, the drift's correlation time (used when any drift is positive).
        predicted: the estimate is the true value plus the fix's error (else the fix itself).
    """

    components: tuple
    sample_ticks: int = 1
    delay_ticks: int = 0
    noise: tuple = ()
    drift: tuple = ()
    drift_time: float = 1.0
    predicted: bool = False

    def __post_init__(self):
        k = len(self.components)
        if tuple(self.components) != tuple(range(self.components[0], self.components[0] + k)):
            raise ValueError(f"Channel.components: expected consecutive state indices, got {self.components}")
        for name in ("noise", "drift"):
            value = np.broadcast_to(np.asarray(getattr(self, name) or 0.0, dtype=float), (k,))
            if not np.all(np.isfinite(value)) or np.any(value < 0):
                raise ValueError(f"Channel.{name}: expected {k} non-negative standard deviations, got {value}")
            object.__setattr__(self, name, tuple(value.tolist()))
        if int(self.sample_ticks) < 1 or int(self.delay_ticks) < 0:
            raise ValueError(f"Channel: expected sample_ticks >= 1 and delay_ticks >= 0, got "
                             f"{self.sample_ticks}, {self.delay_ticks}")
        if self.drifts:
            check_positive(self.drift_time, "Channel.drift_time")

    @property
    def drifts(self):
        return any(self.drift)

    @property
    def exact(self):
        """True if the channel passes the true state through (no error, no delay)."""
        return not (any(self.noise) or self.drifts or self.delay_ticks or
                    (self.sample_ticks > 1 and not self.predicted))

    def noise_size(self, num_quads):
        """Standard normal samples per fix: one per component and quad, twice with drift."""
        return len(self.components) * num_quads * (2 if self.drifts else 1)


class _ChannelState:
    """The discrete-state groups of one channel and its measurement rule."""

    def __init__(self, system, channel, num_quads, period):
        self.channel = c = channel
        self.size = len(c.components) * num_quads
        self.columns = slice(c.components[0], c.components[-1] + 1)  # contiguous components
        self.white = np.array(c.noise)
        self.drift = np.array(c.drift)
        self.phi = math.exp(-c.sample_ticks * period / c.drift_time) if c.drifts else 0.0
        # Between ticks nothing needs keeping when every tick is a fresh, undelayed fix.
        self.stateful = not c.exact and (c.sample_ticks > 1 or c.delay_ticks > 0 or c.drifts)
        self.held = system.DeclareDiscreteState(self.size) if self.stateful else None
        self.drift_index = system.DeclareDiscreteState(self.size) if c.drifts else None
        self.ring = system.DeclareDiscreteState(c.delay_ticks * self.size) if c.delay_ticks else None

    def measurement(self, tick, truth, noise, context):
        """``(measurement (N, k), drift (N, k) or None)`` of ``tick`` (module docstring)."""
        c = self.channel
        if self.held is not None and tick % c.sample_ticks:
            return context.get_discrete_state(self.held).get_value().reshape(truth.shape[0], -1), None
        k = len(c.components)
        white = noise[:self.size].reshape(-1, k) if noise is not None else 0.0
        error = self.white * white
        drift = None
        if c.drifts:
            w = noise[self.size:].reshape(-1, k)
            if tick == 0:
                drift = self.drift * w
            else:
                previous = context.get_discrete_state(self.drift_index).get_value().reshape(-1, k)
                drift = self.phi * previous + math.sqrt(1.0 - self.phi ** 2) * self.drift * w
            error = error + drift
        return (error if c.predicted else truth[:, self.columns] + error), drift

    def delayed(self, tick, truth, noise, context):
        """The measurement ``(N, k)`` the estimate uses at ``tick``."""
        if self.ring is None:
            return self.measurement(tick, truth, noise, context)[0]
        slot = tick % self.channel.delay_ticks
        ring = context.get_discrete_state(self.ring).get_value()
        return ring[slot * self.size:(slot + 1) * self.size].reshape(truth.shape[0], -1)


class SwarmStateSensor(LeafSystem):
    """The swarm's estimated state (module docstring).

    .. pydrake_system::

        name: SwarmStateSensor
        input_ports:
        - state
        output_ports:
        - estimated_state

    ``state`` (12N): the true Drake quadrotor states; ``estimated_state`` (12N): the estimate,
    same layout (world frame, m, rad, m/s, Euler-angle rates rad/s). Discrete updates every
    ``control_period`` h when a source holds, delays or drifts.

    Args:
        num_quads: N.
        control_period: h, s.
        position, onboard: Channels over ``POSITION_COMPONENTS`` and ``ONBOARD_COMPONENTS``.
        seed: the noise's seed; each source draws fix j's samples from ``noise.NoiseStream(seed,
            stream)`` at tick j (streams 1 and 2).
    """

    def __init__(self, num_quads, control_period, position, onboard, seed=0):
        super().__init__()
        self.num_quads = n = check_num_quads(num_quads, "SwarmStateSensor")
        self.period = check_positive(control_period, "SwarmStateSensor control_period")
        if tuple(position.components) != POSITION_COMPONENTS or tuple(onboard.components) != ONBOARD_COMPONENTS:
            raise ValueError("SwarmStateSensor: expected a position channel over (0, 1, 2) and an onboard one "
                             "over (3, ..., 11)")
        self.channels = (position, onboard)
        self._state_port = self.DeclareVectorInputPort("state", STATE_SIZE * n)
        self._states = [_ChannelState(self, c, n, self.period) for c in self.channels]
        self._streams = [NoiseStream(seed, stream, c.noise_size(n)) if any(c.noise) or c.drifts else None
                         for stream, c in enumerate(self.channels, start=1)]
        if any(channel.stateful for channel in self._states):
            self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._estimate_port = self.DeclareVectorOutputPort("estimated_state", STATE_SIZE * n, self._calc_estimate)

    def get_state_input_port(self):
        return self._state_port

    def get_estimated_state_output_port(self):
        return self._estimate_port

    def set_initial_state(self, context, state):
        """Before the first fix: the fixes of ticks before 0 are the error-free ``state``
        ``(N, 12)`` (at rest there), so the estimate starts at the true state."""
        truth = np.asarray(state, dtype=float).reshape(self.num_quads, STATE_SIZE)
        for channel in self._states:
            if not channel.stateful:
                continue
            value = np.zeros(channel.size) if channel.channel.predicted else truth[:, channel.columns].reshape(-1)
            context.SetDiscreteState(channel.held, value)
            if channel.ring is not None:
                context.SetDiscreteState(channel.ring, np.tile(value, channel.channel.delay_ticks))

    def _tick(self, context):
        # The tick the value is for: an update at t_k builds tick k; between ticks the output
        # is the one the next tick will read.
        return int(math.ceil(context.get_time() / self.period - 1e-9))

    def _noise(self, index, tick):
        stream = self._streams[index]
        return None if stream is None else stream.samples(tick // self.channels[index].sample_ticks)

    def _update(self, context, discrete_state):
        tick = self._tick(context)
        truth = vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE)
        for index, channel in enumerate(self._states):
            if not channel.stateful:
                continue
            measurement, drift = channel.measurement(tick, truth, self._noise(index, tick), context)
            discrete_state.get_mutable_vector(channel.held).set_value(measurement.reshape(-1))
            if drift is not None:
                discrete_state.get_mutable_vector(channel.drift_index).set_value(drift.reshape(-1))
            if channel.ring is not None:
                slot = tick % channel.channel.delay_ticks
                ring = discrete_state.get_mutable_vector(channel.ring).get_mutable_value()
                ring[slot * channel.size:(slot + 1) * channel.size] = measurement.reshape(-1)

    def _calc_estimate(self, context, output):
        tick = self._tick(context)
        truth = vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE)
        estimate = output.get_mutable_value().reshape(self.num_quads, STATE_SIZE)
        estimate[...] = truth
        for index, channel in enumerate(self._states):
            if channel.channel.exact:
                continue
            values = channel.delayed(tick, truth, self._noise(index, tick), context)
            if channel.channel.predicted:
                estimate[:, channel.columns] += values
            else:
                estimate[:, channel.columns] = values
