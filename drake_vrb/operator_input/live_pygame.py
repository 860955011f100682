"""Live input from a USB joystick or gamepad, read with pygame (SDL2).

pygame is an optional dependency (``pip install drake-vrb[joystick]``), so it is imported when a
source is made, not with this module.
"""

import logging
import math
import os

import numpy as np

from drake_vrb.operator_input.live import AxisMapping, LiveOperatorSource, PollResult, apply_deadzone
from drake_vrb.operator_input.source import NEUTRAL_COMMAND

logger = logging.getLogger("drake_vrb.operator_input")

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


PYGAME_MISSING = ("the 'joystick' input needs pygame, which is not installed: "
                  "pip install drake-vrb[joystick]")


def import_pygame():
    try:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        import pygame
    except ImportError as error:
        raise ImportError(PYGAME_MISSING) from error
    return pygame


def init_pygame():
    # Headless machines (CI) have no display; SDL's joystick code needs the event loop, which
    # needs a video driver -- the dummy one is enough.  Read sticks while no window has focus.
    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_JOYSTICK_ALLOW_BACKGROUND_EVENTS", "1")
    pygame = import_pygame()
    if not pygame.display.get_init():
        pygame.display.init()
    if not pygame.joystick.get_init():
        pygame.joystick.init()
    return pygame


class PygameJoystickSource(LiveOperatorSource):
    """A USB joystick or gamepad read with pygame (SDL2).

    .. pydrake_system::

        name: PygameJoystickSource
        output_ports:
        - operator_command
        - formation_request
        - input_status

    Ports as every live source (:class:`drake_vrb.operator_input.live.LiveOperatorSource`).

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
        self._pygame = init_pygame()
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
