"""Live operator input: browser gamepad, keyboard, USB joystick and MAVLink sources (paper Sec. IV,
VI-B: one person flies the swarm live). Scripted input and recordings: ``drake_vrb.operator``.

Every source here is a ``LiveOperatorSource``: a Drake ``LeafSystem`` with the outputs that
``drake_vrb.operator.ScriptedOperator`` has -- ``operator_command`` (4) and ``formation_request``
(2), same sign convention -- plus ``input_status`` (3).

The live sources (``MeshcatGamepadSource``, ``MeshcatKeyboardSource``, ``PygameJoystickSource``,
``MavlinkManualControlSource``) add an ``input_status`` port (3): ``[fresh (1/0), seconds since
the last valid sample, rejected sample count]``.  They poll their device in a periodic discrete
update (default every 1/64 s) and keep the last valid command in discrete state.  Safety: when no
valid sample arrived for ``stale_timeout`` seconds (device unplugged, browser gone, MAVLink
silent) the command ramps to neutral at ``1 / neutral_ramp_time`` per second (a message is logged
once) and resumes as soon as valid input returns.  A NaN or out-of-range sample is rejected,
counted, logged and never passed on.
"""

import logging
import math
import os
import time as _time
from dataclasses import dataclass, field

import numpy as np

from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_vrb.operator import (COMMAND_SIZE, NEUTRAL_COMMAND, OperatorRecording, OperatorScript,
                                validate_operator_script)

logger = logging.getLogger("drake_vrb.live_sources")

DEFAULT_PERIOD = 1.0 / 64.0
DEFAULT_STALE_TIMEOUT = 0.5
DEFAULT_NEUTRAL_RAMP_TIME = 0.5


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
        self._realtime_warned = False
        self.realtime_samples: list[tuple[float, float]] = []  # (sim t, wall s) every ~2 s

        # On-screen formation buttons (Meshcat), optionally with key bindings.
        self._meshcat = meshcat
        self._meshcat_buttons = []
        if meshcat is not None:
            keycodes = list(formation_keycodes or [])
            for k, formation in enumerate(self.formation_names):
                keycode = keycodes[k] if k < len(keycodes) else ""
                label = f"Formation {formation}" + (f" ({key_label(keycode)})" if keycode else "")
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
        if not self.realtime_samples:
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

    @property
    def rejected_count(self) -> int:
        """Rejected samples since the last initialization (also ``input_status[2]``)."""
        return self._rejected_total

    def recorded_script(self) -> OperatorScript:
        """The session so far as an ``OperatorScript`` (see ``OperatorRecording.to_script``)."""
        return self.recording.to_script(self.formation_buttons)


def key_label(keycode: str) -> str:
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
