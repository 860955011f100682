"""Scripted operator input (the scenario file's ``operator`` section) and the recording of a
live session as such a script.

``ScriptedOperator`` plays an :class:`OperatorScript` through the operator-source port contract
(:mod:`drake_vrb.operator_input.source`: ports, sign convention and the timing convention that
makes a recorded session replay bit for bit). :func:`record_session` logs a live source's ports
with Drake's own log sinks and turns the logs back into an ``OperatorScript``.
"""


import bisect
import math
from dataclasses import dataclass, field

import numpy as np
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.systems.framework import BasicVector
from pydrake.systems.primitives import LogVectorOutput

from drake_vrb.math.layouts import COMMAND_NAMES, COMMAND_SIZE, REQUEST_ID, REQUESTED_FORMATION
from drake_vrb.operator_input.source import OperatorSource

INTERPOLATIONS = ("hold", "linear")


# --------------------------------------------------------------------------------------------
# Scenario-file dataclasses (pydrake.common.yaml.yaml_load_typed friendly).


@dataclass
class FormationRequest:
    """Request the formation named ``formation`` (a name in the scenario's formation library) at
    ``time`` (s).  It counts for t > time (see the module's timing convention)."""

    time: float = 0.0
    formation: str = ""


@dataclass
class VrbKeyframe:
    """A keyframe of a choreographed VRB: ``position`` [x, y, z] (m, world frame) and ``euler``
    ZYX angles [roll, pitch, yaw] (rad) at ``time`` (s)."""

    time: float = 0.0
    position: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    euler: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class OperatorScript:
    """The ``operator`` section of a scenario file: scripted operator input.

    joystick: samples ``[t, roll, pitch, yaw_rate, throttle]`` (s, then four values in [-1, 1],
        operator convention of this module), times strictly increasing.  Empty = neutral sticks.
    interpolation: ``"hold"`` -- zero-order hold: sample j applies for t_j < t <= t_(j+1)
        (the first sample also before t_0, the last one after the end); this is what a live
        session records.  ``"linear"`` -- piecewise-linear between samples, constant outside.
    formation_requests: ``{time, formation}`` entries, times non-decreasing, names from the
        scenario's formation library.
    keyframes: VRB keyframes for a choreographed VRB (VrbKeyframeSource); empty = teleoperated.
    formation_buttons: device button index for each formation of the library, in library order
        (live sources only; empty = each input's default, see docs/teleop.md).
    """

    joystick: list[list[float]] = field(default_factory=list)
    interpolation: str = "hold"
    formation_requests: list[FormationRequest] = field(default_factory=list)
    keyframes: list[VrbKeyframe] = field(default_factory=list)
    formation_buttons: list[int] = field(default_factory=list)

    def validate(self, formation_names=None):
        """``validate_operator_script`` with keys relative to this section (e.g.
        ``joystick[3]``); raises ``OperatorScriptError`` (a ValueError).  Returns self."""
        return validate_operator_script(self, formation_names, where="")


class OperatorScriptError(ValueError):
    """An invalid ``operator`` section; the message names the key."""


def validate_operator_script(script: OperatorScript, formation_names=None, where: str = "operator"):
    """Check ``script``; raise ``OperatorScriptError`` naming the offending key.

    Checks: interpolation is "hold" or "linear"; every joystick row has 5 finite numbers, times
    strictly increasing, values in [-1, 1]; request times finite and non-decreasing, formation
    names known (when ``formation_names`` is given); keyframes have finite 3-vectors and strictly
    increasing times; formation_buttons are distinct non-negative integers, at most one per
    formation.  Returns ``script`` unchanged.
    """
    p = f"{where}." if where else ""
    if script.interpolation not in INTERPOLATIONS:
        raise OperatorScriptError(
            f"{p}interpolation: expected one of {list(INTERPOLATIONS)}, got {script.interpolation!r}")
    previous_time = -math.inf
    for i, row in enumerate(script.joystick):
        key = f"{p}joystick[{i}]"
        if len(row) != 5:
            raise OperatorScriptError(
                f"{key}: expected 5 numbers [t, roll, pitch, yaw_rate, throttle], got {len(row)}")
        values = np.asarray(row, dtype=float)
        if not np.all(np.isfinite(values)):
            raise OperatorScriptError(f"{key}: non-finite number in {list(row)}")
        if values[0] <= previous_time:
            raise OperatorScriptError(
                f"{key}: times must strictly increase, got t={values[0]} after t={previous_time}")
        previous_time = values[0]
        for name, value in zip(COMMAND_NAMES, values[1:]):
            if not -1.0 <= value <= 1.0:
                raise OperatorScriptError(f"{key}: {name}={value} is outside [-1, 1]")
    previous_time = -math.inf
    names = None if formation_names is None else list(formation_names)
    for i, request in enumerate(script.formation_requests):
        key = f"{p}formation_requests[{i}]"
        if not math.isfinite(request.time):
            raise OperatorScriptError(f"{key}.time: non-finite time {request.time}")
        if request.time < previous_time:
            raise OperatorScriptError(
                f"{key}.time: times must not decrease, got {request.time} after {previous_time}")
        previous_time = request.time
        if names is not None and request.formation not in names:
            raise OperatorScriptError(
                f"{key}.formation: unknown formation {request.formation!r}; known: {names}")
    previous_time = -math.inf
    for i, keyframe in enumerate(script.keyframes):
        key = f"{p}keyframes[{i}]"
        if not math.isfinite(keyframe.time) or keyframe.time <= previous_time:
            raise OperatorScriptError(
                f"{key}.time: times must be finite and strictly increase, got {keyframe.time} "
                f"after {previous_time}")
        previous_time = keyframe.time
        for attribute in ("position", "euler"):
            value = getattr(keyframe, attribute)
            if len(value) != 3 or not np.all(np.isfinite(np.asarray(value, dtype=float))):
                raise OperatorScriptError(f"{key}.{attribute}: expected 3 finite numbers, got {value}")
    buttons = list(script.formation_buttons)
    if buttons:
        if any((not isinstance(b, (int, np.integer))) or b < 0 for b in buttons):
            raise OperatorScriptError(
                f"{p}formation_buttons: expected non-negative integers, got {buttons}")
        if len(set(buttons)) != len(buttons):
            raise OperatorScriptError(f"{p}formation_buttons: duplicate button in {buttons}")
        if names is not None and len(buttons) > len(names):
            raise OperatorScriptError(
                f"{p}formation_buttons: {len(buttons)} buttons for {len(names)} formations {names}")
    return script


# --------------------------------------------------------------------------------------------
# Pure functions.


def joystick_samples(script: OperatorScript) -> np.ndarray:
    """The joystick samples as a ``(K, 5)`` array ``[t, roll, pitch, yaw_rate, throttle]``."""
    return np.asarray(script.joystick, dtype=float).reshape(-1, 5)


def sample_joystick(samples: np.ndarray, times, interpolation: str = "hold") -> np.ndarray:
    """Scripted stick command at ``times`` (shape ``(T,)`` or scalar) -> ``(T, 4)`` (or ``(4,)``).

    ``samples``: ``(K, 5)`` rows ``[t, roll, pitch, yaw_rate, throttle]`` with increasing t.
    "hold": sample j for t_j < t <= t_(j+1) (zero-order hold as a Drake discrete consumer sees a
    value sampled at t_j); sample 0 for t <= t_0; the last sample after t_(K-1).
    "linear": piecewise-linear, constant outside [t_0, t_(K-1)].  No samples: neutral.
    """
    scalar = np.ndim(times) == 0
    t = np.atleast_1d(np.asarray(times, dtype=float))
    samples = np.asarray(samples, dtype=float).reshape(-1, 5)
    if len(samples) == 0:
        out = np.zeros((len(t), COMMAND_SIZE))
    elif interpolation == "hold":
        index = np.searchsorted(samples[:, 0], t, side="left") - 1
        out = samples[np.clip(index, 0, None), 1:]
    elif interpolation == "linear":
        out = np.stack([np.interp(t, samples[:, 0], samples[:, 1 + k]) for k in range(4)], axis=-1)
    else:
        raise ValueError(f"interpolation: expected one of {list(INTERPOLATIONS)}, got {interpolation!r}")
    return out[0] if scalar else out


def _joystick_at(times, rows, t: float, interpolation: str) -> list:
    """``sample_joystick`` at one finite time ``t`` on Python lists -- ``times`` (K floats),
    ``rows`` (K lists of 4) -- with the same numbers: ``bisect`` finds the sample where
    ``searchsorted`` / ``np.interp`` search, and "linear" repeats ``np.interp``'s arithmetic
    (including its retry from the right end on a NaN), so a per-step call costs no numpy
    calls (``ScriptedOperator``)."""
    if not times:
        return [0.0] * COMMAND_SIZE
    if interpolation == "hold":
        return rows[max(bisect.bisect_left(times, t) - 1, 0)]
    j = bisect.bisect_right(times, t) - 1  # times[j] <= t < times[j + 1]
    if j < 0:
        return rows[0]
    if j >= len(times) - 1:
        return rows[-1]
    x0, x1 = times[j], times[j + 1]
    if t == x0:
        return rows[j]
    out = []
    for y0, y1 in zip(rows[j], rows[j + 1]):
        slope = (y1 - y0) / (x1 - x0)
        value = slope * (t - x0) + y0
        if value != value:
            value = slope * (t - x1) + y1
            if value != value and y0 == y1:
                value = y0
        out.append(value)
    return out


def formation_request_at(request_times: np.ndarray, request_indices: np.ndarray, t: float):
    """``[request_id, formation_index]`` at time ``t``: request_id = number of requests with
    time < t (a request counts just after its time, like a live button press sampled at a
    tick); formation_index = the newest counted request's index, -1 before the first."""
    count = int(np.searchsorted(np.asarray(request_times, dtype=float), t, side="left"))
    index = int(request_indices[count - 1]) if count > 0 else -1
    return np.array([float(count), float(index)])


# --------------------------------------------------------------------------------------------
# Scripted operator.


class ScriptedOperator(OperatorSource):
    """The scenario's scripted operator: ``operator_command`` and ``formation_request`` as pure
    functions of context time (no state), see ``sample_joystick`` / ``formation_request_at``.

    .. pydrake_system::

        name: ScriptedOperator
        output_ports:
        - operator_command
        - formation_request

    Ports as every operator source (:mod:`drake_vrb.operator_input.source`).
    """

    def __init__(self, script: OperatorScript, formation_names):
        super().__init__()
        self._formation_names = list(formation_names)
        validate_operator_script(script, self._formation_names)
        self._script = script
        self._samples = joystick_samples(script)
        self._interpolation = script.interpolation
        self._request_times = np.array([r.time for r in script.formation_requests], dtype=float)
        self._request_indices = np.array(
            [self._formation_names.index(r.formation) for r in script.formation_requests], dtype=int)
        # The outputs are evaluated every step: keep the script as Python lists and look the
        # time up with bisect (the values equal sample_joystick / formation_request_at).
        self._sample_times = self._samples[:, 0].tolist()
        self._sample_rows = self._samples[:, 1:].tolist()
        self._request_time_list = self._request_times.tolist()
        self._request_index_list = [float(i) for i in self._request_indices]
        self._declare_operator_ports(self._calc_command, self._calc_request, {self.time_ticket()})

    def _calc_command(self, context, output: BasicVector):
        output.SetFromVector(_joystick_at(self._sample_times, self._sample_rows, context.get_time(),
                                          self._interpolation))

    def _calc_request(self, context, output: BasicVector):
        # = formation_request_at(self._request_times, self._request_indices, t)
        count = bisect.bisect_left(self._request_time_list, context.get_time())
        output.SetFromVector([float(count), self._request_index_list[count - 1] if count else -1.0])


# --------------------------------------------------------------------------------------------
# Recording of a live session.


class SessionRecording:
    """Drake log sinks on an operator source's two ports, sampled at the source's period;
    :meth:`script` turns what they logged into an ``OperatorScript``. Made by
    :func:`record_session`. Everything lives in the simulator's context (the sinks' logs), so a
    cloned context or a second simulator records its own session."""

    def __init__(self, command_logger, request_logger, period, formation_names, formation_buttons=()):
        self._command_logger = command_logger
        self._request_logger = request_logger
        self.period = float(period)
        self.formation_names = list(formation_names)
        self.formation_buttons = [int(b) for b in formation_buttons]

    def commands(self, context):
        """``[t, roll, pitch, yaw_rate, throttle]`` rows: the command after every tick at which it
        changed (the first row at the start time). The sinks sample a value one period after
        the update that set it (publish events precede the updates of their instant), so row
        times are the sample times minus one period."""
        log = self._command_logger.FindLog(context)
        times, values = log.sample_times(), log.data().T
        if len(times) == 0:
            return []
        changed = np.ones(len(times), dtype=bool)
        changed[1:] = np.any(values[1:] != values[:-1], axis=1)
        set_times = np.maximum(times - self.period, times[0])
        set_times[0] = times[0]
        return [[float(t), *map(float, row)] for t, row in zip(set_times[changed], values[changed])]

    def requests(self, context):
        """``(t, formation name)`` of every formation request (times as in :meth:`commands`)."""
        log = self._request_logger.FindLog(context)
        times, values = log.sample_times(), log.data().T
        out = []
        previous_id = values[0, REQUEST_ID] if len(times) else 0.0
        for t, row in zip(times, values):
            if row[REQUEST_ID] > previous_id:
                out.append((float(t - self.period), self.formation_names[int(row[REQUESTED_FORMATION])]))
            previous_id = row[REQUEST_ID]
        return out

    def script(self, context):
        """The session as an ``OperatorScript`` ("hold"): replayed by ``ScriptedOperator`` it
        gives every discrete consumer the values the live source gave."""
        return OperatorScript(
            joystick=self.commands(context),
            interpolation="hold",
            formation_requests=[FormationRequest(time=t, formation=name)
                                for t, name in self.requests(context)],
            keyframes=[],
            formation_buttons=list(self.formation_buttons))


def record_session(builder, source, formation_names, formation_buttons=(), ports=None):
    """Add log sinks on ``source``'s two ports to ``builder`` at the source's ``period``; returns
    the :class:`SessionRecording` that reads them. ``ports``: the ``(operator_command,
    formation_request)`` output ports to log instead, e.g. a diagram's exports of them when the
    source sits inside a sub-diagram."""
    if ports is None:
        ports = (source.get_operator_command_output_port(), source.get_formation_request_output_port())
    command_logger = LogVectorOutput(ports[0], builder, source.period)
    request_logger = LogVectorOutput(ports[1], builder, source.period)
    return SessionRecording(command_logger, request_logger, source.period, formation_names,
                            formation_buttons)


def write_operator_yaml(script: OperatorScript, path) -> None:
    """Write ``script`` as YAML (pydrake yaml_dump_typed; floats round-trip exactly)."""
    with open(path, "w") as f:
        f.write(yaml_dump_typed(script))


def load_operator_yaml(path) -> OperatorScript:
    """Read an ``OperatorScript`` written by ``write_operator_yaml`` (or an ``operator:`` section
    saved on its own)."""
    return yaml_load_typed(schema=OperatorScript, filename=str(path))
