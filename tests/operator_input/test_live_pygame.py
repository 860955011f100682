"""The pygame joystick source against an SDL virtual joystick."""


import numpy as np
import pytest

from drake_vrb.operator_input import live
from drake_vrb.operator_input.live import apply_deadzone
from drake_vrb.operator_input.live_pygame import PygameJoystickSource

FORMATIONS = ["Trapezoid", "Line", "Pentagon", "Pyramid"]
H = live.DEFAULT_PERIOD


# ---------------------------------------------------------------------------- pygame (SDL2)

def test_pygame_joystick_extreme_3d_pro_mapping_buttons_and_unplug(live_harness, virtual_joystick):
    stick = virtual_joystick()
    try:
        source = PygameJoystickSource(FORMATIONS, device="virtual", mapping="extreme3dpro")
        harness = live_harness(source)
        simulator = harness.simulator
        stick.axis(0, 0.5)    # stick right -> roll right
        stick.axis(1, -0.7)   # stick forward -> pitch forward
        stick.axis(2, 0.3)    # twist right -> yaw right (negative yaw rate)
        stick.axis(3, -0.4)   # slider toward "+" -> climb
        simulator.AdvanceTo(0.25)
        command, request, status = harness.ports()
        np.testing.assert_allclose(command, apply_deadzone([0.5, 0.7, -0.3, 0.4], 0.05), atol=1e-4)
        assert status[0] == 1 and request[0] == 0
        stick.button(3, True)  # button "4" -> formation 1 ("Line")
        simulator.AdvanceTo(0.25 + H)
        stick.button(3, False)
        simulator.AdvanceTo(0.25 + 2 * H)
        _, request, _ = harness.ports()
        np.testing.assert_array_equal(request, [1, 1])
        stick.button(0, True)  # the trigger is not a formation button
        simulator.AdvanceTo(0.25 + 3 * H)
        _, request, _ = harness.ports()
        np.testing.assert_array_equal(request, [1, 1])
    finally:
        stick.detach()
    simulator.AdvanceTo(0.25 + 3 * H + source.stale_timeout + source.neutral_ramp_time + H)
    command, _, status = harness.ports()
    np.testing.assert_array_equal(command, 0.0)
    assert status[0] == 0


def test_pygame_missing_device_and_mapping_errors():
    with pytest.raises(ValueError, match="no joystick named like 'no-such-stick'"):
        PygameJoystickSource(FORMATIONS, device="no-such-stick")
    with pytest.raises(ValueError, match="mapping"):
        PygameJoystickSource(FORMATIONS, mapping="xbox360")


def test_missing_pygame_gives_the_install_hint(monkeypatch):
    import sys
    monkeypatch.setitem(sys.modules, "pygame", None)  # "import pygame" now raises ImportError
    with pytest.raises(ImportError, match=r"pip install drake-vrb\[joystick\]"):
        PygameJoystickSource(FORMATIONS)
