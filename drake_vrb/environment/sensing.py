"""What the controller knows of the quads: an estimate of the state with noise, a sample rate
and a latency, from two sources.

* The **position fix** (motion capture, GNSS): position only, sampled every ``period``, seen
  ``latency`` later. Either *held* -- the estimate is the fix itself, held until the next one
  arrives (motion capture fed to the controller: its latency and its sample hold are seen in
  flight) -- or *predicted* -- the estimator carries the position between fixes and across the
  latency with the inertial sensors (as PX4's EKF2 does for GNSS with its delayed fusion), so
  the estimate is the true position plus the error of the latest fix that has arrived.
* The **onboard estimate** (inertial sensors and the onboard filter): attitude, velocity and
  Euler-angle rates at every control tick, ``latency`` late.

Each fix's error is white noise (``noise``) plus first-order Gauss-Markov drifts (correlation
time ``drift_time``: ``d_k = phi d_(k-1) + sqrt(1 - phi^2) sigma w_k``,
``phi = exp(-period / drift_time)``, started stationary), which is how GNSS errors wander: each
quad's own (``drift``: multipath, receiver noise) and one that every quad shares
(``common_drift``: the satellites' orbit and clock errors and the atmosphere's delays, the
same for receivers a few kilometres apart -- why differential GNSS works).

Timing, on the control grid of period h (every period and latency a whole number of ticks;
a period shorter than h samples at every tick, which is all the controller can read): fix j is
taken at its tick from the true state and its own standard normal samples, and the estimate at
tick k uses the latest fix taken at or before tick ``k - latency / h`` (with latency 0 the
output is direct feedthrough of ``state``). The noise of fix j is a seeded function of j
(``noise.NoiseStream``), so a seed reproduces a run.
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
            each quad's drift (the components' units).
        drift_time: s, the drifts' correlation time (used when any drift is positive).
        predicted: the estimate is the true value plus the fix's error (else the fix itself).
        common_drift: ``(len(components),)`` standard deviations of the drift every quad shares.
    """

    components: tuple
    sample_ticks: int = 1
    delay_ticks: int = 0
    noise: tuple = ()
    drift: tuple = ()
    drift_time: float = 1.0
    predicted: bool = False
    common_drift: tuple = ()

    def __post_init__(self):
        k = len(self.components)
        if tuple(self.components) != tuple(range(self.components[0], self.components[0] + k)):
            raise ValueError(f"Channel.components: expected consecutive state indices, got {self.components}")
        for name in ("noise", "drift", "common_drift"):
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
        return any(self.drift) or any(self.common_drift)

    @property
    def exact(self):
        """True if the channel passes the true state through (no error, no delay)."""
        return not (any(self.noise) or self.drifts or self.delay_ticks or
                    (self.sample_ticks > 1 and not self.predicted))

    @property
    def noisy(self):
        """Indices (into ``components``) of the components with white noise."""
        return np.flatnonzero(self.noise)

    def noise_size(self, num_quads):
        """Standard normal samples per fix: one per noisy component and quad, and with drift one
        per component and quad and one per component (the shared drift)."""
        return num_quads * len(self.noisy) + ((num_quads + 1) * len(self.components) if self.drifts else 0)


class _ChannelState:
    """One channel's discrete state -- the fixes not yet superseded at the estimate, in a ring,
    and the drift -- and its rules. Fix j is taken at tick ``j S`` and used from tick
    ``j S + D`` to ``j S + D + S - 1`` (S sample ticks, D delay ticks), so ``ceil(D / S) + 1``
    slots hold every fix still to be read; the ring is written only at fix ticks."""

    def __init__(self, system, channel, num_quads, period, noise):
        self.channel = c = channel
        self.size = len(c.components) * num_quads
        self.columns = slice(c.components[0], c.components[-1] + 1)  # contiguous components
        noisy = c.noisy
        self.white = np.array(c.noise)[noisy]
        self.noisy = slice(noisy[0], noisy[-1] + 1) if noisy.size and np.all(np.diff(noisy) == 1) else noisy
        self.noisy_count = noisy.size
        self.drift, self.common_drift = np.array(c.drift), np.array(c.common_drift)
        self.noise = noise  # the fixes' NoiseStream, or None without error
        self.phi = math.exp(-c.sample_ticks * period / c.drift_time) if c.drifts else 0.0
        self.slots = -(-c.delay_ticks // c.sample_ticks) + 1
        # A fresh, undelayed fix at every tick needs nothing kept between ticks: its estimate is
        # the truth plus that tick's white noise, added in place on the noisy columns.
        self.stateful = not c.exact and (c.sample_ticks > 1 or c.delay_ticks > 0 or c.drifts)
        first = c.components[0]
        self.noisy_columns = (slice(first + self.noisy.start, first + self.noisy.stop)
                              if isinstance(self.noisy, slice) else first + self.noisy)
        self.ring = system.DeclareDiscreteState(self.slots * self.size) if self.stateful else None
        # each quad's drift, then the shared one
        self.drift_index = system.DeclareDiscreteState(self.size + len(c.components)) if c.drifts else None

    def fix(self, index, truth, context):
        """``(measurement (N, k), drift (N, k) or None)`` of fix ``index`` (module docstring)."""
        c = self.channel
        k, n = len(c.components), truth.shape[0]
        noise = None if self.noise is None else self.noise.samples(index)
        white = n * self.noisy_count
        error = 0.0
        if white and self.noisy_count == k:
            error = self.white * noise[:white].reshape(n, k)
        elif white:
            error = np.zeros((n, k))
            error[:, self.noisy] = self.white * noise[:white].reshape(n, -1)
        drift = None
        if c.drifts:
            w = noise[white:].reshape(n + 1, k)
            sigma = np.vstack([np.broadcast_to(self.drift, (n, k)), self.common_drift])
            if index == 0:
                drift = sigma * w
            else:
                previous = context.get_discrete_state(self.drift_index).get_value().reshape(-1, k)
                drift = self.phi * previous + math.sqrt(1.0 - self.phi ** 2) * sigma * w
            error = error + drift[:n] + drift[n]
        return (error if c.predicted else truth[:, self.columns] + error), drift

    def seen(self, tick, truth, context):
        """The measurement ``(N, k)`` the estimate uses at ``tick``: the latest fix taken at or
        before ``tick - D`` (before the first, the initial one in the ring)."""
        c = self.channel
        index = (tick - c.delay_ticks) // c.sample_ticks
        if c.delay_ticks == 0 and tick % c.sample_ticks == 0:
            return self.fix(index, truth, context)[0]  # taken now: the ring gets it at this tick's update
        slot = index % self.slots
        return context.get_discrete_state(self.ring).get_value()[slot * self.size:(slot + 1) * self.size].reshape(
            truth.shape[0], -1)

    def update(self, tick, truth, context, discrete_state):
        """At fix tick ``tick``: store the fix in its slot (and the drift)."""
        index = tick // self.channel.sample_ticks
        measurement, drift = self.fix(index, truth, context)
        slot = index % self.slots
        ring = discrete_state.get_mutable_vector(self.ring).get_mutable_value()
        ring[slot * self.size:(slot + 1) * self.size] = measurement.reshape(-1)
        if drift is not None:
            discrete_state.get_mutable_vector(self.drift_index).set_value(drift.reshape(-1))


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
        self._states = [_ChannelState(self, c, n, self.period, NoiseStream(seed, stream, c.noise_size(n))
                                      if any(c.noise) or c.drifts else None)
                        for stream, c in enumerate(self.channels, start=1)]
        for channel in self._states:
            if channel.stateful:
                self.DeclarePeriodicDiscreteUpdateEvent(
                    channel.channel.sample_ticks * self.period, 0.0,
                    lambda context, discrete_state, channel=channel: self._update(channel, context, discrete_state))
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
            if channel.stateful:
                value = np.zeros(channel.size) if channel.channel.predicted else truth[:, channel.columns].reshape(-1)
                context.SetDiscreteState(channel.ring, np.tile(value, channel.slots))

    def _tick(self, context):
        # The tick the value is for: an update at t_k builds tick k; between ticks the output
        # is the one the next tick will read.
        return int(math.ceil(context.get_time() / self.period - 1e-9))

    def _truth(self, context):
        return vector_view(self._state_port, context).reshape(self.num_quads, STATE_SIZE)

    def _update(self, channel, context, discrete_state):
        channel.update(self._tick(context), self._truth(context), context, discrete_state)

    def _calc_estimate(self, context, output):
        tick = self._tick(context)
        truth = self._truth(context)
        estimate = output.get_mutable_value().reshape(self.num_quads, STATE_SIZE)
        estimate[...] = truth
        for channel in self._states:
            if channel.channel.exact:
                continue
            if not channel.stateful:
                estimate[:, channel.noisy_columns] += channel.white * channel.noise.samples(tick).reshape(
                    self.num_quads, -1)
                continue
            values = channel.seen(tick, truth, context)
            if channel.channel.predicted:
                estimate[:, channel.columns] += values
            else:
                estimate[:, channel.columns] = values
