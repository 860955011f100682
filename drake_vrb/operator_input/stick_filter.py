"""Joystick signal conditioning (paper Sec. IV): low-pass, differentiate, integrate yaw.

Each of roll, pitch, yaw_rate, throttle goes through the first-order low-pass
``x' = (u - x) / tau`` the paper applies against hand jitter. The paper differentiates the
filtered roll, pitch (and throttle) numerically; for a first-order filter the derivative is
known exactly, ``x' = (u - x) / tau``, so that is what is output -- no noisy finite difference.
Yaw is the exact integral of the filtered yaw rate. Everything is discretised exactly for a
zero-order-held input over each ``period``:

    x[k+1]   = u + (x[k] - u) exp(-h / tau)
    yaw[k+1] = yaw[k] + u_r h + (x_r[k] - u_r) tau (1 - exp(-h / tau))

The state after the update at t_k holds the values at t_{k+1} (Drake's discrete convention:
they are exact at the update instants); derivatives are the left limits ``(u_k - x[k+1])/tau``.

Bad samples (any non-finite entry, or any entry outside [-1, 1]) are rejected as a whole: the
filter keeps using the last accepted command (initially zero: sticks centred), and the
rejection is counted on ``input_rejections`` -- never clamped, never silently dropped. With
``on_invalid="raise"`` a bad sample stops the simulation with a message naming the entry.
"""

import dataclasses

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_vrb.math.checks import check_positive, finite_array
from drake_vrb.math.layouts import (
    COMMAND_NAMES,
    COMMAND_SIZE,
    DEFAULT_PERIOD,
    FILTERED_COMMAND_SIZE,
    FILTERED_NAMES,
    FILTERED_YAW,
)

__all__ = ["COMMAND_NAMES", "FILTERED_NAMES", "JoystickFilter", "JoystickFilterParams",
           "check_command", "filter_step"]
# Entries of the input_rejections output.
NON_FINITE, OUT_OF_RANGE = 0, 1


@dataclasses.dataclass
class JoystickFilterParams:
    """``time_constant`` tau (s) of the first-order stick filter. 0.1 s removes hand jitter
    (>~ 2 Hz) and adds about 0.1 s of lag."""

    time_constant: float = 0.1

    def __post_init__(self):
        check_positive(self.time_constant, "JoystickFilterParams.time_constant (s)")


def check_command(command):
    """Why a raw ``(4,)`` operator command is invalid, or None if it is valid.

    Returns ``(kind, message)`` with kind ``"non_finite"`` or ``"out_of_range"``.
    """
    command = np.asarray(command, dtype=float)
    bad = ~np.isfinite(command)
    if bad.any():
        names = [COMMAND_NAMES[i] for i in np.flatnonzero(bad)]
        return "non_finite", f"operator_command {names}: expected finite numbers, got {command.tolist()}"
    bad = np.abs(command) > 1.0
    if bad.any():
        names = [COMMAND_NAMES[i] for i in np.flatnonzero(bad)]
        return "out_of_range", f"operator_command {names}: expected values in [-1, 1], got {command.tolist()}"
    return None


def filter_step(filtered, command, time_constant, period):
    """Exact ZOH step of the stick filter.

    Args:
        filtered: ``(8,)`` current ``filtered_command`` (layout above).
        command: ``(4,)`` accepted raw command [roll, pitch, yaw_rate, throttle].
    Returns:
        ``(8,)`` the ``filtered_command`` one ``period`` later.
    """
    decay = float(np.exp(-period / time_constant))
    return np.array(_filter_step(np.asarray(filtered, dtype=float).tolist(),
                                 np.asarray(command, dtype=float).tolist(),
                                 float(time_constant), float(period), decay))


def _filter_step(filtered, command, time_constant, period, decay):
    """:func:`filter_step` on Python floats (lists of 8 and 4; ``decay = exp(-period /
    time_constant)``) -> list of 8: the same IEEE operations without a numpy call each."""
    roll, _, pitch, _, yaw, yaw_rate, throttle, _ = filtered
    u_roll, u_pitch, u_rate, u_throttle = command
    roll = u_roll + (roll - u_roll) * decay
    pitch = u_pitch + (pitch - u_pitch) * decay
    new_rate = u_rate + (yaw_rate - u_rate) * decay
    throttle = u_throttle + (throttle - u_throttle) * decay
    yaw = yaw + u_rate * period + (yaw_rate - u_rate) * time_constant * (1.0 - decay)
    return [roll, (u_roll - roll) / time_constant, pitch, (u_pitch - pitch) / time_constant,
            yaw, new_rate, throttle, (u_throttle - throttle) / time_constant]


class JoystickFilter(LeafSystem):
    """First-order stick filter with exact derivatives and integrated yaw (module docstring).

    .. pydrake_system::

        name: JoystickFilter
        input_ports:
        - operator_command
        output_ports:
        - filtered_command
        - input_rejections

    ``operator_command`` (4): ``[roll, pitch, yaw_rate, throttle]``, each in [-1, 1].
    ``filtered_command`` (8): ``[roll, roll_dot, pitch, pitch_dot, yaw, yaw_rate, throttle,
    throttle_dot]`` (yaw in rad, the others in stick units and per second).
    ``input_rejections`` (2): ``[non-finite samples, out-of-range samples]`` so far.

    Args:
        period: s, update period (default 1/128).
        time_constant: s (default ``JoystickFilterParams().time_constant``).
        initial_yaw: rad, the integrated yaw at t = 0.
        on_invalid: ``"hold"`` (count, keep the last accepted command) or ``"raise"``.
    """

    def __init__(self, period=DEFAULT_PERIOD, time_constant=None, initial_yaw=0.0, on_invalid="hold"):
        super().__init__()
        time_constant = JoystickFilterParams().time_constant if time_constant is None else time_constant
        JoystickFilterParams(time_constant)  # validates
        self.period = check_positive(period, "JoystickFilter period")
        if on_invalid not in ("hold", "raise"):
            raise ValueError(f"JoystickFilter on_invalid: expected 'hold' or 'raise', got {on_invalid!r}")
        initial_yaw = float(finite_array(initial_yaw, "JoystickFilter initial_yaw", ()))
        self.time_constant = float(time_constant)
        self._decay = float(np.exp(-self.period / self.time_constant))
        self.on_invalid = on_invalid
        self._command_port = self.DeclareVectorInputPort("operator_command", COMMAND_SIZE)
        initial = np.zeros(FILTERED_COMMAND_SIZE)
        initial[FILTERED_YAW] = initial_yaw
        self._filtered_index = self.DeclareDiscreteState(initial)
        self._accepted_index = self.DeclareDiscreteState(COMMAND_SIZE)  # last accepted raw command
        self._rejections_index = self.DeclareDiscreteState(2)  # [non_finite, out_of_range]
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, 0.0, self._update)
        self._filtered_port = self.DeclareStateOutputPort("filtered_command", self._filtered_index)
        self._rejections_port = self.DeclareStateOutputPort("input_rejections", self._rejections_index)

    def get_operator_command_input_port(self):
        return self._command_port

    def get_filtered_command_output_port(self):
        return self._filtered_port

    def get_input_rejections_output_port(self):
        return self._rejections_port

    def _update(self, context, discrete_state):
        command = self._command_port.Eval(context)
        values = command.tolist()
        # Every sample is checked (the operator is an external input); the chained
        # comparisons are False for NaN, so only a suspect sample takes check_command.
        problem = None
        if not all(-1.0 <= value <= 1.0 for value in values):
            problem = check_command(command)
        if problem is not None:
            kind, message = problem
            if self.on_invalid == "raise":
                raise ValueError(f"JoystickFilter at t = {context.get_time():.6g} s: {message}")
            rejections = discrete_state.get_mutable_vector(self._rejections_index)
            slot = NON_FINITE if kind == "non_finite" else OUT_OF_RANGE
            rejections.SetAtIndex(slot, rejections.GetAtIndex(slot) + 1)
            values = context.get_discrete_state(self._accepted_index).get_value().tolist()
        else:
            discrete_state.get_mutable_vector(self._accepted_index).set_value(command)
        filtered = context.get_discrete_state(self._filtered_index).get_value().tolist()
        discrete_state.get_mutable_vector(self._filtered_index).set_value(
            _filter_step(filtered, values, self.time_constant, self.period, self._decay))

    def rejection_counts(self, context):
        """``{"non_finite": n, "out_of_range": m}`` rejected samples so far."""
        counts = context.get_discrete_state(self._rejections_index).get_value()
        return {"non_finite": int(counts[NON_FINITE]), "out_of_range": int(counts[OUT_OF_RANGE])}
