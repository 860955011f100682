"""Live operator input (paper Sec. IV, VI-B: one person flies the swarm live): the base class of
the live sources and the device-independent pieces they share.

Every live source is a ``LiveOperatorSource``: an operator source (the port contract of
:mod:`drake_vrb.operator_input.source`) plus ``input_status`` (3): ``[fresh (1/0), seconds since
the last valid sample, rejected sample count]``. The devices are one module each:
``live_meshcat`` (browser gamepad and keyboard through Meshcat), ``live_pygame`` (USB joystick)
and ``live_mavlink`` (MANUAL_CONTROL). A source polls its device in a periodic discrete update
(default every 1/64 s) and keeps the last valid command in discrete state. Safety: when no valid
sample arrived for ``stale_timeout`` seconds (device unplugged, browser gone, MAVLink silent)
the command ramps to neutral at ``1 / neutral_ramp_time`` per second (a message is logged once)
and resumes as soon as valid input returns. A NaN or out-of-range sample is rejected, counted,
logged and never passed on.
"""

import logging
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import EventStatus

from drake_vrb.math.layouts import COMMAND_SIZE
from drake_vrb.operator_input.scripted import OperatorScript, validate_operator_script
from drake_vrb.operator_input.source import OperatorSource

logger = logging.getLogger("drake_vrb.operator_input")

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


def rising_edges(previous_mask: int, mask: int) -> list[int]:
    """Bit indices that are set in ``mask`` but not in ``previous_mask`` (button presses)."""
    pressed = int(mask) & ~int(previous_mask)
    return [bit for bit in range(max(pressed.bit_length(), 0)) if pressed >> bit & 1]


# --------------------------------------------------------------------------------------------
# The base class.

# Discrete state layout of a live source.
_CMD = slice(0, COMMAND_SIZE)
(_REQUEST_ID, _FORMATION_INDEX, _LAST_VALID_TIME, _REJECTED, _FRESH, _EVER_VALID,
 _STALE_ANNOUNCED, _RECEIVED) = range(COMMAND_SIZE, COMMAND_SIZE + 8)
_STATE_SIZE = COMMAND_SIZE + 8


@dataclass
class PollResult:
    """One device poll.  ``command``: the device's current command (4,) or None when the device
    has nothing (unplugged, silent).  ``valid``: False if it held NaN / out-of-range values.
    ``pressed``: formation indices whose button went down since the last poll.  ``new_rejects``:
    rejected samples seen in this poll (a rejected message is counted once).  ``received``: device
    messages read in this poll."""

    command: np.ndarray | None = None
    valid: bool = True
    pressed: list[int] = field(default_factory=list)
    new_rejects: int = 0
    detail: str = ""
    received: int = 0


class LiveOperatorSource(OperatorSource):
    """Base class of the live sources: periodic polling, validation, staleness, neutral ramp,
    formation requests and optional Meshcat formation buttons.

    .. pydrake_system::

        name: LiveOperatorSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    ``operator_command`` (4) and ``formation_request`` (2) as every operator source
    (:mod:`drake_vrb.operator_input.source`); ``input_status`` (3): ``[fresh (1/0), seconds
    since the last valid sample, rejected sample count]``.

    Everything the simulation depends on -- the command, the request counter, staleness and
    the rejection and message counters -- is discrete state in the Context; a session is
    recorded by log sinks on the ports (``scripted.record_session``). What stays on the object
    is the device's own bookkeeping (previous button masks, click counters, latched keyboard
    levels): a source is bound to one device, polled by one simulator.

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
        self._declare_operator_ports(self._calc_command, self._calc_request, {self.xd_ticket()})
        self._status_port = self.DeclareVectorOutputPort(
            "input_status", 3, self._calc_status,
            prerequisites_of_calc={self.xd_ticket(), self.time_ticket()})

    def get_input_status_output_port(self):
        return self._status_port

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
        x = context.get_discrete_state(self._state_index).get_value().copy()
        x[_LAST_VALID_TIME] = context.get_time()
        discrete_state.get_mutable_vector(self._state_index).SetFromVector(x)
        return EventStatus.Succeeded()

    def _update(self, context, discrete_state):
        t = context.get_time()
        x = context.get_discrete_state(self._state_index).get_value().copy()
        result = self._poll(t)
        pressed = list(result.pressed) + self._poll_meshcat_buttons()
        x[_RECEIVED] += result.received
        if result.new_rejects:
            x[_REJECTED] += result.new_rejects
            # Log the first few and then every 100th so a noisy device cannot flood the console.
            if x[_REJECTED] <= 5 or x[_REJECTED] % 100 == 0:
                logger.warning("%s: rejected input sample at t=%.3f s (%s); %d rejected so far",
                               self.get_name(), t, result.detail or "invalid value",
                               int(x[_REJECTED]))
        accepted = result.command is not None and result.valid and is_valid_command(result.command)
        if result.command is not None and result.valid and not accepted:
            # A subclass produced an out-of-range command: still never pass it on.
            x[_REJECTED] += 1
            logger.warning("%s: rejected command %s at t=%.3f s", self.get_name(),
                           np.asarray(result.command).tolist(), t)
        if accepted:
            x[_CMD] = np.asarray(result.command, dtype=float)
            x[_LAST_VALID_TIME] = t
            x[_EVER_VALID] = 1.0
            if x[_STALE_ANNOUNCED]:
                logger.warning("%s: input resumed at t=%.3f s", self.get_name(), t)
                x[_STALE_ANNOUNCED] = 0.0
        age = t - x[_LAST_VALID_TIME]
        fresh = accepted or (x[_EVER_VALID] and age <= self.stale_timeout)
        if not fresh:
            x[_CMD] = ramp_toward_neutral(x[_CMD], self.period, self.neutral_ramp_time)
            if age > self.stale_timeout and not x[_STALE_ANNOUNCED]:
                what = "no valid input yet" if not x[_EVER_VALID] else (
                    f"no valid input for {age:.2f} s (> stale_timeout {self.stale_timeout} s)")
                logger.warning("%s: %s at t=%.3f s: sticks ramp to neutral, the VRB brakes to "
                               "a hover", self.get_name(), what, t)
                x[_STALE_ANNOUNCED] = 1.0
                self._on_stale()
        x[_FRESH] = 1.0 if fresh else 0.0
        # One request per tick (the newest press wins): the planner replans toward it anyway.
        if pressed:
            index = int(pressed[-1])
            x[_REQUEST_ID] += 1.0
            x[_FORMATION_INDEX] = float(index)
            logger.info("%s: formation request %d -> %s at t=%.3f s", self.get_name(),
                        int(x[_REQUEST_ID]), self.formation_names[index], t)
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

    def rejected_count(self, context) -> int:
        """Rejected samples so far (also ``input_status[2]``)."""
        return int(context.get_discrete_state(self._state_index).get_value()[_REJECTED])

    def messages_received(self, context) -> int:
        """Device messages received so far (as counted by the subclass)."""
        return int(context.get_discrete_state(self._state_index).get_value()[_RECEIVED])

    def input_report(self, context) -> dict:
        """The session's input counters, as ``summary.json`` reports them under
        ``operator_input`` and teleop prints them: ``messages_received``, ``rejected`` and what
        the device adds (``_device_report``)."""
        return {"messages_received": self.messages_received(context), "rejected": self.rejected_count(context),
                **self._device_report()}

    def _device_report(self) -> dict:
        return {}


def key_label(keycode: str) -> str:
    for prefix in ("Key", "Digit"):
        if keycode.startswith(prefix):
            return keycode[len(prefix):]
    return keycode


def raw_key(*values) -> str:
    """A hashable key of a raw device sample; repr keeps NaN distinguishable (nan != nan) so a
    repeated bad message is counted once."""
    return repr(values)
