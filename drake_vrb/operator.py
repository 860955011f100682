"""Operator input: the scripted operator of a scenario file and the live teleoperation sources.

Every source here is one Drake ``LeafSystem`` with the same two output ports (docs/interfaces.md):

* ``operator_command`` (4): ``[roll, pitch, yaw_rate, throttle]``, each in [-1, 1], the raw stick
  signal that ``JoystickFilter`` consumes (paper Sec. IV: roll phi_J, pitch theta_J, yaw rate
  psi_dot_J and thrust f_J).  Sign convention (the "operator convention", see docs/teleop.md):

  - ``roll`` +1 = stick full right = bank right (positive roll about the forward body x axis in
    Drake's x-forward, y-left, z-up frame tilts the thrust toward -y, i.e. to the right);
  - ``pitch`` +1 = stick full forward = nose down (positive pitch about body +y tilts the thrust
    toward +x), i.e. fly forward;
  - ``yaw_rate`` +1 = full counter-clockwise yaw seen from above (positive rate about world +z,
    i.e. turn LEFT); twisting a stick to the right therefore gives a negative yaw rate;
  - ``throttle`` +1 = climb, 0 = hold altitude, -1 = descend (a velocity command, so the
    neutral/lost-input command 0 means hover).

  All zeros is the neutral command: the VRB source's filter chain brakes the VRB to a hover.
* ``formation_request`` (2): ``[request_id, formation_index]``.  A new request is signalled by
  ``request_id`` increasing (a sampled signal cannot carry events); ``formation_index`` indexes
  the scenario's ``FormationLibrary.names`` and is -1 before the first request.

The live sources (``MeshcatGamepadSource``, ``MeshcatKeyboardSource``, ``PygameJoystickSource``,
``MavlinkManualControlSource``) add an ``input_status`` port (3): ``[fresh (1/0), seconds since
the last valid sample, rejected sample count]``.  They poll their device in a periodic discrete
update (default every 1/64 s) and keep the last valid command in discrete state.  Safety: when no
valid sample arrived for ``stale_timeout`` seconds (device unplugged, browser gone, MAVLink
silent) the command ramps to neutral at ``1 / neutral_ramp_time`` per second (a message is logged
once) and resumes as soon as valid input returns.  A NaN or out-of-range sample is rejected,
counted, logged and never passed on.

Timing convention (exact replay).  A live source's output is its discrete state: the command
polled at tick ``t_k`` is seen by other discrete systems from their first update AFTER ``t_k``
(Drake computes all discrete updates at one time from the pre-update state).  ``ScriptedOperator``
uses the same zero-order-hold convention -- sample ``j`` takes effect for ``t > t_j`` and a
formation request at time ``t_r`` counts for ``t > t_r`` -- so a recorded session replayed from
its ``operator.yaml`` feeds every discrete consumer bit-identical values.
"""


import bisect
import logging
import math
import os
import time as _time
from dataclasses import dataclass, field

import numpy as np

from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

logger = logging.getLogger("drake_vrb.operator")

COMMAND_SIZE = 4
COMMAND_NAMES = ("roll", "pitch", "yaw_rate", "throttle")
NEUTRAL_COMMAND = np.zeros(COMMAND_SIZE)
INTERPOLATIONS = ("hold", "linear")
DEFAULT_PERIOD = 1.0 / 64.0
DEFAULT_STALE_TIMEOUT = 0.5
DEFAULT_NEUTRAL_RAMP_TIME = 0.5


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


def apply_deadzone(values, deadzone: float) -> np.ndarray:
    """Radial-free per-axis deadzone: |x| <= deadzone -> 0, else rescaled so that the output is
    continuous and still reaches +-1: sign(x) (|x| - dz) / (1 - dz).  Shape preserved."""
    x = np.asarray(values, dtype=float)
    if not 0.0 <= deadzone < 1.0:
        raise ValueError(f"deadzone: expected 0 <= deadzone < 1, got {deadzone}")
    magnitude = np.maximum(np.abs(x) - deadzone, 0.0) / (1.0 - deadzone)
    return np.sign(x) * magnitude


def is_valid_command(command) -> bool:
    """True iff ``command`` has 4 finite entries, each in [-1, 1]."""
    c = np.asarray(command, dtype=float)
    return c.shape == (COMMAND_SIZE,) and bool(np.all(np.isfinite(c))) and bool(np.all(np.abs(c) <= 1.0))


def ramp_toward_neutral(command, dt: float, ramp_time: float) -> np.ndarray:
    """Move each axis toward 0 by at most ``dt / ramp_time`` (a full deflection reaches neutral in
    ``ramp_time`` seconds): the smooth input-loss fallback."""
    c = np.asarray(command, dtype=float)
    if ramp_time <= 0.0:
        return np.zeros_like(c)
    step = dt / ramp_time
    return np.sign(c) * np.maximum(np.abs(c) - step, 0.0)


@dataclass(frozen=True)
class AxisMapping:
    """Device axes -> operator command.  Each entry is ``(axis_index, sign)``: the command value
    is ``sign * axes[axis_index]`` (after the deadzone)."""

    roll: tuple[int, float]
    pitch: tuple[int, float]
    yaw_rate: tuple[int, float]
    throttle: tuple[int, float]
    default_first_button: int = 0  # formation k -> button default_first_button + k

    def command(self, axes, deadzone: float = 0.0) -> np.ndarray:
        """``axes`` (device values in [-1, 1]) -> ``(4,)`` command; raises IndexError when the
        device has too few axes."""
        axes = np.asarray(axes, dtype=float)
        raw = np.array([sign * axes[index] for index, sign in
                        (self.roll, self.pitch, self.yaw_rate, self.throttle)])
        return apply_deadzone(raw, deadzone)

    @property
    def num_axes(self) -> int:
        return 1 + max(self.roll[0], self.pitch[0], self.yaw_rate[0], self.throttle[0])


# W3C "standard" gamepad (browser Gamepad API, as Meshcat forwards it): axes 0 left x, 1 left y
# (down positive), 2 right x, 3 right y (down positive).  "Mode 2": left stick = yaw (x) and
# throttle (y), right stick = roll (x) and pitch (y).  Buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB ...
W3C_STANDARD_GAMEPAD = AxisMapping(roll=(2, 1.0), pitch=(3, -1.0), yaw_rate=(0, -1.0),
                                   throttle=(1, -1.0), default_first_button=0)

# SDL joystick axes (pygame.joystick) of the paper's Logitech Extreme 3D Pro: 0 stick x (right
# positive), 1 stick y (forward negative), 2 twist (right positive), 3 slider (toward "+" is
# negative).  Buttons: 0 trigger, 1 thumb, 2..5 = top buttons "3".."6", 6..11 = base "7".."12";
# formations default to buttons "3", "4", ... so the trigger and thumb stay free.
EXTREME_3D_PRO = AxisMapping(roll=(0, 1.0), pitch=(1, -1.0), yaw_rate=(2, -1.0),
                             throttle=(3, -1.0), default_first_button=2)

# SDL joystick axes of an XInput-style pad on Linux (xpad / evdev order): 0 left x, 1 left y
# (down positive), 2 left trigger, 3 right x, 4 right y (down positive), 5 right trigger.
# Mode 2 as above.  Buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB ...
SDL_GAMEPAD = AxisMapping(roll=(3, 1.0), pitch=(4, -1.0), yaw_rate=(0, -1.0),
                          throttle=(1, -1.0), default_first_button=0)

JOYSTICK_MAPPINGS = {"extreme3dpro": EXTREME_3D_PRO, "gamepad": SDL_GAMEPAD}

MAVLINK_INVALID_AXIS = 32767  # INT16_MAX: "axis not provided" in MANUAL_CONTROL


def manual_control_to_command(x, y, z, r, throttle_range: str = "0..1000"):
    """MAVLink MANUAL_CONTROL axes -> ``(command (4,), valid: bool)``.

    x forward (pitch), y right (roll), r yaw clockwise-positive (NED; so yaw_rate = -r), each in
    [-1000, 1000]; z throttle in 0..1000 (QGroundControl; 500 = hold altitude) or, with
    ``throttle_range="-1000..1000"``, in [-1000, 1000].  INT16_MAX marks an axis the sender does
    not provide: it reads as neutral.  Any other value out of range (or non-finite) makes the
    sample invalid.
    """
    def axis(value, low, high, scale, offset=0.0):
        if value == MAVLINK_INVALID_AXIS:
            return 0.0, True
        value = float(value)
        if not (math.isfinite(value) and low <= value <= high):
            return math.nan, False
        return (value - offset) / scale, True

    if throttle_range == "0..1000":
        z_args = (0.0, 1000.0, 500.0, 500.0)
    elif throttle_range == "-1000..1000":
        z_args = (-1000.0, 1000.0, 1000.0, 0.0)
    else:
        raise ValueError(f"throttle_range: expected '0..1000' or '-1000..1000', got {throttle_range!r}")
    pitch, ok_x = axis(x, -1000.0, 1000.0, 1000.0)
    roll, ok_y = axis(y, -1000.0, 1000.0, 1000.0)
    throttle, ok_z = axis(z, *z_args)
    yaw, ok_r = axis(r, -1000.0, 1000.0, 1000.0)
    command = np.array([roll, pitch, -yaw, throttle])
    return command, bool(ok_x and ok_y and ok_z and ok_r)


def rising_edges(previous_mask: int, mask: int) -> list[int]:
    """Bit indices that are set in ``mask`` but not in ``previous_mask`` (button presses)."""
    pressed = int(mask) & ~int(previous_mask)
    return [bit for bit in range(max(pressed.bit_length(), 0)) if pressed >> bit & 1]


# --------------------------------------------------------------------------------------------
# Scripted operator.


class ScriptedOperator(LeafSystem):
    """The scenario's scripted operator: ``operator_command`` and ``formation_request`` as pure
    functions of context time (no state), see ``sample_joystick`` / ``formation_request_at``."""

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
        self.DeclareVectorOutputPort("operator_command", COMMAND_SIZE, self._calc_command,
                                     prerequisites_of_calc={self.time_ticket()})
        self.DeclareVectorOutputPort("formation_request", 2, self._calc_request,
                                     prerequisites_of_calc={self.time_ticket()})

    def _calc_command(self, context, output: BasicVector):
        output.SetFromVector(_joystick_at(self._sample_times, self._sample_rows, context.get_time(),
                                          self._interpolation))

    def _calc_request(self, context, output: BasicVector):
        # = formation_request_at(self._request_times, self._request_indices, t)
        count = bisect.bisect_left(self._request_time_list, context.get_time())
        output.SetFromVector([float(count), self._request_index_list[count - 1] if count else -1.0])


# --------------------------------------------------------------------------------------------
# Recording of a live session.


@dataclass
class OperatorRecording:
    """What a live source passed on: ``commands`` [t, roll, pitch, yaw_rate, throttle] rows (the
    output after every tick at which it changed, including the neutral ramp on input loss),
    ``requests`` (t, formation name), and ``raw_samples`` (every accepted device sample)."""

    commands: list[list[float]] = field(default_factory=list)
    requests: list[tuple[float, str]] = field(default_factory=list)
    raw_samples: list[list[float]] = field(default_factory=list)

    def clear(self):
        self.commands.clear()
        self.requests.clear()
        self.raw_samples.clear()

    def to_script(self, formation_buttons=()) -> OperatorScript:
        """The session as an ``OperatorScript`` ("hold"): replayed by ``ScriptedOperator`` it
        gives every discrete consumer the values the live source gave."""
        return OperatorScript(
            joystick=[list(map(float, row)) for row in self.commands],
            interpolation="hold",
            formation_requests=[FormationRequest(time=float(t), formation=name)
                                for t, name in self.requests],
            keyframes=[],
            formation_buttons=[int(b) for b in formation_buttons])


def write_operator_yaml(script: OperatorScript, path) -> None:
    """Write ``script`` as YAML (pydrake yaml_dump_typed; floats round-trip exactly)."""
    from pydrake.common.yaml import yaml_dump_typed
    with open(path, "w") as f:
        f.write(yaml_dump_typed(script))


def load_operator_yaml(path) -> OperatorScript:
    """Read an ``OperatorScript`` written by ``write_operator_yaml`` (or an ``operator:`` section
    saved on its own)."""
    from pydrake.common.yaml import yaml_load_typed
    return yaml_load_typed(schema=OperatorScript, filename=str(path))


# --------------------------------------------------------------------------------------------
# Live sources.

# Discrete state layout of a live source.
_CMD = slice(0, 4)
_REQUEST_ID, _FORMATION_INDEX, _LAST_VALID_TIME, _REJECTED, _FRESH = 4, 5, 6, 7, 8
_STATE_SIZE = 9


@dataclass
class PollResult:
    """One device poll.  ``command``: the device's current command (4,) or None when the device
    has nothing (unplugged, silent).  ``valid``: False if it held NaN / out-of-range values.
    ``pressed``: formation indices whose button went down since the last poll.  ``new_rejects``:
    rejected samples seen in this poll (a rejected message is counted once)."""

    command: np.ndarray | None = None
    valid: bool = True
    pressed: list[int] = field(default_factory=list)
    new_rejects: int = 0
    detail: str = ""


class LiveOperatorSource(LeafSystem):
    """Base class of the live sources: periodic polling, validation, staleness, neutral ramp,
    formation requests, optional Meshcat formation buttons, recording and a real-time monitor.

    Subclasses implement ``_poll(t) -> PollResult`` (device I/O only) and may override
    ``_on_stale()`` (e.g. reset latched keyboard levels).
    """

    def __init__(self, formation_names, *, period: float = DEFAULT_PERIOD,
                 stale_timeout: float = DEFAULT_STALE_TIMEOUT,
                 neutral_ramp_time: float = DEFAULT_NEUTRAL_RAMP_TIME,
                 formation_buttons=None, default_first_button: int = 0,
                 meshcat=None, formation_keycodes=None, name: str = "operator"):
        super().__init__()
        if not period > 0.0:
            raise ValueError(f"period: expected > 0 s, got {period}")
        if not stale_timeout > 0.0:
            raise ValueError(f"stale_timeout: expected > 0 s, got {stale_timeout}")
        if not neutral_ramp_time >= 0.0:
            raise ValueError(f"neutral_ramp_time: expected >= 0 s, got {neutral_ramp_time}")
        self.set_name(name)
        self.formation_names = list(formation_names)
        self.period = float(period)
        self.stale_timeout = float(stale_timeout)
        self.neutral_ramp_time = float(neutral_ramp_time)
        if formation_buttons:
            buttons = [int(b) for b in formation_buttons]
            validate_operator_script(OperatorScript(formation_buttons=buttons), self.formation_names)
        else:
            buttons = [default_first_button + k for k in range(len(self.formation_names))]
        self.formation_buttons = buttons
        self.recording = OperatorRecording()
        self._stale_announced = False
        self._ever_valid = False
        self._rejected_total = 0
        self._wall_start = None
        self._realtime_warned = False
        self.realtime_samples: list[tuple[float, float]] = []  # (sim t, wall s) every ~2 s

        # On-screen formation buttons (Meshcat), optionally with key bindings.
        self._meshcat = meshcat
        self._meshcat_buttons = []
        if meshcat is not None:
            keycodes = list(formation_keycodes or [])
            for k, formation in enumerate(self.formation_names):
                keycode = keycodes[k] if k < len(keycodes) else ""
                label = f"Formation {formation}" + (f" ({_key_label(keycode)})" if keycode else "")
                meshcat.AddButton(label, keycode)
                self._meshcat_buttons.append(label)
        self._meshcat_clicks = [0] * len(self._meshcat_buttons)

        initial = np.zeros(_STATE_SIZE)
        initial[_FORMATION_INDEX] = -1.0
        self._state_index = self.DeclareDiscreteState(initial)
        # First poll one period after the start: the initial neutral state holds on [0, period],
        # exactly what the recording's first row (t = 0, neutral) replays.
        self.DeclarePeriodicDiscreteUpdateEvent(self.period, self.period, self._update)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclareVectorOutputPort("operator_command", COMMAND_SIZE, self._calc_command,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("formation_request", 2, self._calc_request,
                                     prerequisites_of_calc={self.xd_ticket()})
        self.DeclareVectorOutputPort("input_status", 3, self._calc_status,
                                     prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})

    # -- to implement --------------------------------------------------------------------
    def _poll(self, t: float) -> PollResult:  # pragma: no cover - abstract
        raise NotImplementedError

    def _on_stale(self):
        """Called once when the input goes stale."""

    def close(self):
        """Release the device (sockets, Meshcat buttons)."""
        if self._meshcat is not None:
            for label in self._meshcat_buttons:
                try:
                    self._meshcat.DeleteButton(label)
                except RuntimeError:
                    pass
            self._meshcat_buttons = []

    # -- framework callbacks ---------------------------------------------------------------
    def _initialize(self, context, discrete_state):
        self.recording.clear()
        self._stale_announced = False
        self._ever_valid = False
        self._rejected_total = 0
        self._wall_start = None
        self._realtime_warned = False
        self.realtime_samples.clear()
        x = context.get_discrete_state(self._state_index).get_value().copy()
        x[_LAST_VALID_TIME] = context.get_time()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
        self.recording.commands.append([float(context.get_time()), *map(float, x[_CMD])])
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state):
        t = context.get_time()
        x = context.get_discrete_state(self._state_index).get_value().copy()
        self._monitor_realtime(t)
        result = self._poll(t)
        pressed = list(result.pressed) + self._poll_meshcat_buttons()
        if result.new_rejects:
            self._rejected_total += result.new_rejects
            x[_REJECTED] += result.new_rejects
            # Log the first few and then every 100th so a noisy device cannot flood the console.
            if self._rejected_total <= 5 or self._rejected_total % 100 == 0:
                logger.warning("%s: rejected input sample at t=%.3f s (%s); %d rejected so far",
                               self.get_name(), t, result.detail or "invalid value",
                               self._rejected_total)
        accepted = result.command is not None and result.valid and is_valid_command(result.command)
        if result.command is not None and result.valid and not accepted:
            # A subclass produced an out-of-range command: still never pass it on.
            x[_REJECTED] += 1
            self._rejected_total += 1
            logger.warning("%s: rejected command %s at t=%.3f s", self.get_name(),
                           np.asarray(result.command).tolist(), t)
        if accepted:
            command = np.asarray(result.command, dtype=float)
            x[_CMD] = command
            x[_LAST_VALID_TIME] = t
            self._ever_valid = True
            self.recording.raw_samples.append([float(t), *map(float, command)])
            if self._stale_announced:
                logger.warning("%s: input resumed at t=%.3f s", self.get_name(), t)
                self._stale_announced = False
        age = t - x[_LAST_VALID_TIME]
        fresh = accepted or (self._ever_valid and age <= self.stale_timeout)
        if not fresh:
            x[_CMD] = ramp_toward_neutral(x[_CMD], self.period, self.neutral_ramp_time)
            if age > self.stale_timeout and not self._stale_announced:
                what = "no valid input yet" if not self._ever_valid else (
                    f"no valid input for {age:.2f} s (> stale_timeout {self.stale_timeout} s)")
                logger.warning("%s: %s at t=%.3f s: sticks ramp to neutral, the VRB brakes to "
                               "a hover", self.get_name(), what, t)
                self._stale_announced = True
                self._on_stale()
        x[_FRESH] = 1.0 if fresh else 0.0
        # One request per tick (the newest press wins): the planner replans toward it anyway.
        if pressed:
            index = int(pressed[-1])
            x[_REQUEST_ID] += 1.0
            x[_FORMATION_INDEX] = float(index)
            self.recording.requests.append((float(t), self.formation_names[index]))
            logger.info("%s: formation request %d -> %s at t=%.3f s", self.get_name(),
                        int(x[_REQUEST_ID]), self.formation_names[index], t)
        if self.recording.commands[-1][1:] != list(map(float, x[_CMD])):
            self.recording.commands.append([float(t), *map(float, x[_CMD])])
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
        return EventStatus.Succeeded()

    def _calc_command(self, context, output):
        output.SetFromVector(context.get_discrete_state(self._state_index).get_value()[_CMD])

    def _calc_request(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector(x[[_REQUEST_ID, _FORMATION_INDEX]])

    def _calc_status(self, context, output):
        x = context.get_discrete_state(self._state_index).get_value()
        output.SetFromVector([x[_FRESH], context.get_time() - x[_LAST_VALID_TIME], x[_REJECTED]])

    # -- helpers ---------------------------------------------------------------------------
    def formation_for_button(self, button: int):
        """Formation index bound to device ``button``, or None."""
        try:
            return self.formation_buttons.index(int(button))
        except ValueError:
            return None

    def _poll_meshcat_buttons(self) -> list[int]:
        pressed = []
        for k, label in enumerate(self._meshcat_buttons):
            clicks = self._meshcat.GetButtonClicks(label)
            if clicks > self._meshcat_clicks[k]:
                pressed.append(k)
            self._meshcat_clicks[k] = clicks
        return pressed

    def _monitor_realtime(self, t: float):
        """Sim time vs wall time every ~2 s; warn once when below 0.9x real time (only matters
        when the simulator runs with a target real-time rate)."""
        now = _time.monotonic()
        if self._wall_start is None:
            self._wall_start = (t, now)
            self.realtime_samples.append((t, now))
            return
        last_t, last_wall = self.realtime_samples[-1]
        if now - last_wall >= 2.0:
            self.realtime_samples.append((t, now))
            rate = (t - last_t) / (now - last_wall)
            if rate < 0.9 and not self._realtime_warned:
                logger.warning("simulation cannot keep real time: %.2fx over the last %.1f s of "
                               "wall time (input is sampled in simulated time)", rate, now - last_wall)
                self._realtime_warned = True

    def measured_realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second since the first poll (nan before 2 polls)."""
        if self._wall_start is None:
            return math.nan
        t0, w0 = self._wall_start
        t1, w1 = self.realtime_samples[-1]
        return (t1 - t0) / (w1 - w0) if w1 > w0 else math.nan

    @property
    def rejected_count(self) -> int:
        """Rejected samples since the last initialization (also ``input_status[2]``)."""
        return self._rejected_total

    def recorded_script(self) -> OperatorScript:
        """The session so far as an ``OperatorScript`` (see ``OperatorRecording.to_script``)."""
        return self.recording.to_script(self.formation_buttons)


def _key_label(keycode: str) -> str:
    for prefix in ("Key", "Digit"):
        if keycode.startswith(prefix):
            return keycode[len(prefix):]
    return keycode


def _raw_key(*values) -> str:
    # repr keeps NaN distinguishable (nan != nan) so a repeated bad message is counted once.
    return repr(values)


class MeshcatGamepadSource(LiveOperatorSource):
    """The browser's Gamepad API through Drake's Meshcat (``Meshcat.GetGamepad()``).

    W3C standard mapping, "mode 2" (``W3C_STANDARD_GAMEPAD``): left stick x -> yaw rate (right =
    turn right = negative), left stick y -> throttle (up = climb), right stick x -> roll, right
    stick y -> pitch (up = forward).  ``deadzone`` per axis (default 0.05) with rescaling.
    Formation k -> button ``formation_buttons[k]`` (default button k: A, B, X, Y, LB, RB, ...),
    a press = value crossing 0.5 upward.  The browser sends a pad only after a button press on
    the page, and only when a value changes; an unplugged pad arrives as empty axes, and with
    ``require_connection`` a closed browser tab counts as lost input too.
    """

    def __init__(self, meshcat, formation_names, *, deadzone: float = 0.05,
                 mapping: AxisMapping = W3C_STANDARD_GAMEPAD, require_connection: bool = True,
                 show_formation_buttons: bool = True, **kwargs):
        apply_deadzone(0.0, deadzone)  # validates
        self._gamepad_meshcat = meshcat
        self.deadzone = float(deadzone)
        self.mapping = mapping
        self.require_connection = require_connection
        self._previous_pressed = set()
        self._last_key = None
        kwargs.setdefault("default_first_button", mapping.default_first_button)
        super().__init__(formation_names, meshcat=meshcat if show_formation_buttons else None,
                         **kwargs)

    def _poll(self, t):
        if self.require_connection and self._gamepad_meshcat.GetNumActiveConnections() == 0:
            return PollResult()
        pad = self._gamepad_meshcat.GetGamepad()
        if pad.index is None or len(pad.axes) < self.mapping.num_axes:
            self._previous_pressed = set()
            return PollResult()
        axes = np.asarray(pad.axes, dtype=float)
        buttons = np.asarray(pad.button_values, dtype=float)
        key = _raw_key(pad.index, pad.axes, pad.button_values)
        is_new = key != self._last_key
        self._last_key = key
        bad_axes = [i for i, a in enumerate(axes) if not (math.isfinite(a) and -1.0 <= a <= 1.0)]
        bad_buttons = [i for i, b in enumerate(buttons) if not (math.isfinite(b) and 0.0 <= b <= 1.0)]
        if bad_axes or bad_buttons:
            detail = f"gamepad axes {bad_axes} / buttons {bad_buttons} not finite or out of range: " \
                     f"axes={list(pad.axes)} buttons={list(pad.button_values)}"
            return PollResult(command=NEUTRAL_COMMAND, valid=False,
                              new_rejects=1 if is_new else 0, detail=detail)
        down = {int(i) for i in np.flatnonzero(buttons > 0.5)}
        pressed = []
        for button in sorted(down - self._previous_pressed):
            index = self.formation_for_button(button)
            if index is not None:
                pressed.append(index)
        self._previous_pressed = down
        return PollResult(command=self.mapping.command(axes, self.deadzone), pressed=pressed)


# Keyboard bindings: Meshcat button label -> (keycode, axis, direction).
KEYBOARD_BINDINGS = (
    ("Forward (W)", "KeyW", 1, +1.0),
    ("Back (S)", "KeyS", 1, -1.0),
    ("Right (D)", "KeyD", 0, +1.0),
    ("Left (A)", "KeyA", 0, -1.0),
    ("Yaw left (Q)", "KeyQ", 2, +1.0),
    ("Yaw right (E)", "KeyE", 2, -1.0),
    ("Up (R)", "KeyR", 3, +1.0),
    ("Down (F)", "KeyF", 3, -1.0),
)
KEYBOARD_NEUTRAL = ("Hover (Space)", "Space")
KEYBOARD_FORMATION_KEYCODES = tuple(f"Digit{k}" for k in range(1, 10)) + ("Digit0",)


class MeshcatKeyboardSource(LiveOperatorSource):
    """Keyboard control through Meshcat buttons with key bindings (``Meshcat.AddButton(name,
    keycode)`` + ``GetButtonClicks``), for when no stick is plugged in.

    The browser reports key presses (clicks), not key holds, so each press steps a latched axis
    level by ``step`` (default 0.25; holding a key auto-repeats): W/S pitch forward/back, D/A
    roll right/left, Q/E yaw left/right, R/F throttle up/down; Space = all axes neutral (hover).
    Levels stay within [-1, 1] (a press beyond full deflection does nothing).  Digits 1..9, 0 =
    formations 1..10 (also on-screen buttons).  With ``require_connection`` (default) a closed
    browser tab is lost input: the levels reset to neutral.
    """

    def __init__(self, meshcat, formation_names, *, step: float = 0.25,
                 require_connection: bool = True, **kwargs):
        if not 0.0 < step <= 1.0:
            raise ValueError(f"step: expected 0 < step <= 1, got {step}")
        self._keyboard_meshcat = meshcat
        self.step = float(step)
        self.require_connection = require_connection
        self._levels = np.zeros(COMMAND_SIZE)
        self._labels = [label for label, *_ in KEYBOARD_BINDINGS] + [KEYBOARD_NEUTRAL[0]]
        for label, keycode, *_ in KEYBOARD_BINDINGS:
            meshcat.AddButton(label, keycode)
        meshcat.AddButton(*KEYBOARD_NEUTRAL)
        self._clicks = {label: 0 for label in self._labels}
        super().__init__(formation_names, meshcat=meshcat,
                         formation_keycodes=KEYBOARD_FORMATION_KEYCODES, **kwargs)

    def _on_stale(self):
        self._levels[:] = 0.0

    def _new_clicks(self, label):
        clicks = self._keyboard_meshcat.GetButtonClicks(label)
        new = clicks - self._clicks[label]
        self._clicks[label] = clicks
        return new

    def _poll(self, t):
        if self.require_connection and self._keyboard_meshcat.GetNumActiveConnections() == 0:
            for label in self._labels:  # swallow clicks made while stale
                self._new_clicks(label)
            return PollResult()
        for label, _, axis, direction in KEYBOARD_BINDINGS:
            new = self._new_clicks(label)
            if new:
                self._levels[axis] = float(np.clip(self._levels[axis] + direction * self.step * new,
                                                   -1.0, 1.0))
        if self._new_clicks(KEYBOARD_NEUTRAL[0]):
            self._levels[:] = 0.0
        return PollResult(command=self._levels.copy())

    def close(self):
        for label in self._labels:
            try:
                self._keyboard_meshcat.DeleteButton(label)
            except RuntimeError:
                pass
        super().close()


PYGAME_MISSING = ("the 'joystick' input needs pygame, which is not installed: "
                  "pip install drake-vrb[joystick]")


def _import_pygame():
    try:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
    except ImportError as error:
        raise ImportError(PYGAME_MISSING) from error
    return pygame


def list_pygame_joysticks():
    """``[(index, name)]`` of the joysticks SDL sees (initializes pygame's joystick module)."""
    pygame = _init_pygame()
    return [(i, pygame.joystick.Joystick(i).get_name()) for i in range(pygame.joystick.get_count())]


def _init_pygame():
    # Headless machines (CI) have no display; SDL's joystick code needs the event loop, which
    # needs a video driver -- the dummy one is enough.  Read sticks while no window has focus.
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    pygame = _import_pygame()
    if not pygame.display.get_init():
        pygame.display.init()
    if not pygame.joystick.get_init():
        pygame.joystick.init()
    return pygame


class PygameJoystickSource(LiveOperatorSource):
    """A USB joystick or gamepad read with pygame (SDL2).

    ``device``: joystick index (int) or a case-insensitive substring of its name.
    ``mapping``: ``"extreme3dpro"`` (the paper's Logitech Extreme 3D Pro: stick x = roll, stick y
    = pitch, twist = yaw rate, slider = throttle; formations on buttons "3", "4", ... = indices
    2, 3, ...), ``"gamepad"`` (XInput-style pad, mode 2: left stick yaw/throttle, right stick
    roll/pitch; formations on A, B, X, Y, ...), or an ``AxisMapping``.  Unplugging the device
    makes the input stale (neutral ramp); plugging it back in (same name) resumes.
    pygame is an optional dependency: ``pip install drake-vrb[joystick]``.
    """

    def __init__(self, formation_names, *, device=0, mapping="extreme3dpro",
                 deadzone: float = 0.05, **kwargs):
        self._pygame = _init_pygame()
        if isinstance(mapping, str):
            if mapping not in JOYSTICK_MAPPINGS:
                raise ValueError(f"mapping: expected one of {list(JOYSTICK_MAPPINGS)}, got {mapping!r}")
            mapping = JOYSTICK_MAPPINGS[mapping]
        apply_deadzone(0.0, deadzone)
        self.mapping = mapping
        self.deadzone = float(deadzone)
        self._joystick = self._open(device)
        self.device_name = self._joystick.get_name()
        if self._joystick.get_numaxes() < mapping.num_axes:
            raise ValueError(f"device: {self.device_name!r} has {self._joystick.get_numaxes()} axes, "
                             f"the mapping needs {mapping.num_axes}")
        self._instance_id = self._joystick.get_instance_id()
        self._attached = True
        kwargs.setdefault("default_first_button", mapping.default_first_button)
        super().__init__(formation_names, **kwargs)

    def _open(self, device):
        pygame = self._pygame
        pygame.event.pump()
        devices = [(i, pygame.joystick.Joystick(i).get_name())
                   for i in range(pygame.joystick.get_count())]
        if isinstance(device, (int, np.integer)) or (isinstance(device, str) and device.isdigit()):
            index = int(device)
            if not 0 <= index < len(devices):
                raise ValueError(f"device: no joystick with index {index}; found {devices or 'none'}")
        else:
            matches = [i for i, name in devices if str(device).lower() in name.lower()]
            if not matches:
                raise ValueError(f"device: no joystick named like {device!r}; found {devices or 'none'}")
            index = matches[0]
        joystick = pygame.joystick.Joystick(index)
        joystick.init()
        return joystick

    def _poll(self, t):
        pygame = self._pygame
        pressed = []
        for event in pygame.event.get((pygame.JOYBUTTONDOWN, pygame.JOYDEVICEADDED,
                                       pygame.JOYDEVICEREMOVED)):
            if event.type == pygame.JOYDEVICEREMOVED and event.instance_id == self._instance_id:
                self._attached = False
                logger.warning("%s: joystick %r unplugged", self.get_name(), self.device_name)
            elif event.type == pygame.JOYDEVICEADDED and not self._attached:
                joystick = pygame.joystick.Joystick(event.device_index)
                if joystick.get_name() == self.device_name:
                    joystick.init()
                    self._joystick, self._instance_id = joystick, joystick.get_instance_id()
                    self._attached = True
                    logger.warning("%s: joystick %r plugged in again", self.get_name(), self.device_name)
            elif (event.type == pygame.JOYBUTTONDOWN and self._attached
                  and event.instance_id == self._instance_id):
                index = self.formation_for_button(event.button)
                if index is not None:
                    pressed.append(index)
        if not self._attached:
            return PollResult()
        axes = [self._joystick.get_axis(i) for i in range(self._joystick.get_numaxes())]
        if not all(math.isfinite(a) and -1.0 <= a <= 1.0 for a in axes):
            return PollResult(command=NEUTRAL_COMMAND, valid=False, new_rejects=1,
                              detail=f"joystick axes {axes}")
        return PollResult(command=self.mapping.command(axes, self.deadzone), pressed=pressed)


def _import_mavutil():
    # MAVLink 2 parsing also accepts MAVLink 1 frames; QGroundControl speaks MAVLink 2.  pymavlink
    # picks its wire protocol from MAVLINK20 at import time.
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
        logger.warning("pymavlink was imported for MAVLink 1 before drake_vrb set MAVLINK20=1: "
                       "MAVLink 2 frames (QGroundControl's default) will not parse; set "
                       "MAVLINK20=1 in the environment")
    return mavutil


class MavlinkManualControlSource(LiveOperatorSource):
    """MAVLink MANUAL_CONTROL (e.g. QGroundControl's joystick) received with pymavlink.

    ``endpoint``: a pymavlink connection string, default ``udpin:0.0.0.0:14550`` (listen; reply
    to whoever sent last).  With QGroundControl on the same machine (it listens on 14550 itself)
    use ``udpout:127.0.0.1:14550``.  Axis mapping: see ``manual_control_to_command`` (x forward
    = pitch, y right = roll, r yaw (clockwise +), z throttle 0..1000 with 500 = hold altitude).
    ``buttons`` bitmask: bit ``formation_buttons[k]`` (default bit k) requests formation k on its
    rising edge.  Messages addressed to another system (``target`` not 0 nor ``system_id``) are
    ignored.  The source answers with a HEARTBEAT (MAV_TYPE_QUADROTOR) every
    ``heartbeat_period`` wall-clock seconds so that a ground station lists the swarm as a
    vehicle.  Reading is non-blocking (drains the socket at every tick); the input goes stale
    when no valid MANUAL_CONTROL arrived for ``stale_timeout`` s.
    """

    def __init__(self, formation_names, *, endpoint: str = "udpin:0.0.0.0:14550",
                 system_id: int = 1, component_id: int = 1, heartbeat_period: float = 1.0,
                 throttle_range: str = "0..1000", **kwargs):
        manual_control_to_command(0, 0, 500, 0, throttle_range)  # validates throttle_range
        mavutil = _import_mavutil()
        self._mavutil = mavutil
        self.endpoint = endpoint
        self.system_id = int(system_id)
        self.throttle_range = throttle_range
        self.heartbeat_period = float(heartbeat_period)
        try:
            self._connection = mavutil.mavlink_connection(
                endpoint, source_system=self.system_id, source_component=int(component_id))
        except Exception as error:  # pymavlink raises bare exceptions for bad strings/ports
            raise ValueError(f"mavlink endpoint {endpoint!r}: {error}") from error
        self._previous_buttons = 0
        self._last_heartbeat = -math.inf
        self.messages_received = 0
        self.heartbeats_sent = 0
        super().__init__(formation_names, **kwargs)

    def _send_heartbeat(self):
        now = _time.monotonic()
        if now - self._last_heartbeat < self.heartbeat_period:
            return
        self._last_heartbeat = now
        m = self._mavutil.mavlink
        try:
            self._connection.mav.heartbeat_send(
                m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_GENERIC,
                m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | m.MAV_MODE_FLAG_SAFETY_ARMED,
                0, m.MAV_STATE_ACTIVE)
            self.heartbeats_sent += 1
        except OSError as error:  # e.g. udpout to an unreachable host
            logger.debug("heartbeat not sent: %s", error)

    def _poll(self, t):
        self._send_heartbeat()
        latest, rejects, pressed, detail = None, 0, [], ""
        while True:
            try:
                message = self._connection.recv_msg()
            except (OSError, ValueError) as error:
                logger.debug("mavlink receive error: %s", error)
                break
            if message is None:
                break
            if message.get_type() != "MANUAL_CONTROL":
                continue
            if message.target not in (0, self.system_id):
                continue
            self.messages_received += 1
            command, valid = manual_control_to_command(message.x, message.y, message.z, message.r,
                                                       self.throttle_range)
            if not valid:
                rejects += 1
                detail = (f"MANUAL_CONTROL x={message.x} y={message.y} z={message.z} r={message.r} "
                          f"out of range")
                continue
            for bit in rising_edges(self._previous_buttons, message.buttons):
                index = self.formation_for_button(bit)
                if index is not None:
                    pressed.append(index)
            self._previous_buttons = int(message.buttons)
            latest = command
        return PollResult(command=latest, pressed=pressed, new_rejects=rejects, detail=detail)

    def close(self):
        try:
            self._connection.close()
        except Exception:  # noqa: BLE001 - closing a dead socket
            pass
        super().close()
