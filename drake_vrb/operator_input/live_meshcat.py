"""Live input through Drake's Meshcat: the browser's Gamepad API and keyboard keys."""

import math

import numpy as np

from drake_vrb.math.layouts import COMMAND_SIZE
from drake_vrb.operator_input.live import AxisMapping, LiveOperatorSource, PollResult, apply_deadzone, raw_key
from drake_vrb.operator_input.source import NEUTRAL_COMMAND

# W3C "standard" gamepad (browser Gamepad API, as Meshcat forwards it): axes 0 left x, 1 left y
# (down positive), 2 right x, 3 right y (down positive).  "Mode 2": left stick = yaw (x) and
# throttle (y), right stick = roll (x) and pitch (y).  Buttons 0 A, 1 B, 2 X, 3 Y, 4 LB, 5 RB ...
W3C_STANDARD_GAMEPAD = AxisMapping(roll=(2, 1.0), pitch=(3, -1.0), yaw_rate=(0, -1.0),
                                   throttle=(1, -1.0), default_first_button=0)


class MeshcatGamepadSource(LiveOperatorSource):
    """The browser's Gamepad API through Drake's Meshcat (``Meshcat.GetGamepad()``).

    .. pydrake_system::

        name: MeshcatGamepadSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    Ports as every live source (:class:`drake_vrb.operator_input.live.LiveOperatorSource`).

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
        key = raw_key(pad.index, pad.axes, pad.button_values)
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

    .. pydrake_system::

        name: MeshcatKeyboardSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    Ports as every live source (:class:`drake_vrb.operator_input.live.LiveOperatorSource`).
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
