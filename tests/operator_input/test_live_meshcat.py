"""Meshcat gamepad and keyboard sources, driven by injected browser messages."""

import math

import msgpack
import numpy as np

from drake_vrb.operator_input import live
from drake_vrb.operator_input.live import apply_deadzone
from drake_vrb.operator_input.live_meshcat import MeshcatGamepadSource, MeshcatKeyboardSource

FORMATIONS = ["Trapezoid", "Line", "Pentagon", "Pyramid"]
H = live.DEFAULT_PERIOD


# ---------------------------------------------------------------------------- Meshcat



def test_meshcat_gamepad_moves_the_command_and_buttons_request_formations(meshcat, live_harness,
                                                                          inject_gamepad):
    source = MeshcatGamepadSource(meshcat, FORMATIONS, require_connection=False, deadzone=0.05)
    try:
        harness = live_harness(source)
        simulator = harness.simulator
        # Right stick up-right, left stick up: forward + right + climb; no yaw.
        inject_gamepad(meshcat, [0.0, -0.6, 0.5, -0.8], [0.0] * 16)
        simulator.AdvanceTo(0.25)
        command, request, status = harness.ports()
        assert command[0] > 0.4 and command[1] > 0.7 and command[2] == 0 and command[3] > 0.5
        np.testing.assert_allclose(command, apply_deadzone([0.5, 0.8, 0.0, 0.6], 0.05))
        assert status[0] == 1 and request[0] == 0
        buttons = [0.0] * 16
        buttons[1] = 1.0  # B -> formation 1 ("Line")
        inject_gamepad(meshcat, [0.0, -0.6, 0.5, -0.8], buttons)
        simulator.AdvanceTo(0.5)
        _, request, _ = harness.ports()
        np.testing.assert_array_equal(request, [1, 1])
        # Out-of-range and NaN axes: rejected, counted once per message, command held.
        inject_gamepad(meshcat, [0.0, 2.0, 0.0, 0.0], [0.0] * 16)
        simulator.AdvanceTo(0.5 + 4 * H)
        inject_gamepad(meshcat, [math.nan, 0.0, 0.0, 0.0], [0.0] * 16)
        simulator.AdvanceTo(0.5 + 8 * H)
        held, request, status = harness.ports()
        np.testing.assert_array_equal(held, command)
        assert status[2] == 2 and request[0] == 1
        # Unplugged (the browser sends an empty pad): neutral within stale_timeout + ramp time.
        inject_gamepad(meshcat, None, None)
        simulator.AdvanceTo(0.5 + 8 * H + source.stale_timeout + source.neutral_ramp_time + H)
        command, _, status = harness.ports()
        np.testing.assert_array_equal(command, 0.0)
        assert status[0] == 0
    finally:
        source.close()


def test_meshcat_keyboard_bindings(meshcat, live_harness):
    source = MeshcatKeyboardSource(meshcat, FORMATIONS, require_connection=False, step=0.25)

    def press(label, times=1):
        for _ in range(times):
            meshcat._InjectWebsocketMessage(msgpack.packb({"type": "button", "name": label}))

    try:
        harness = live_harness(source)
        simulator = harness.simulator
        press("Forward (W)", 2)
        press("Right (D)")
        press("Yaw right (E)")
        press("Up (R)", 6)  # saturates at full deflection
        simulator.AdvanceTo(0.1)
        command, _, _ = harness.ports()
        np.testing.assert_array_equal(command, [0.25, 0.5, -0.25, 1.0])
        press("Formation Pentagon (3)")
        simulator.AdvanceTo(0.2)
        _, request, _ = harness.ports()
        np.testing.assert_array_equal(request, [1, 2])
        press("Hover (Space)")
        simulator.AdvanceTo(0.3)
        command, _, _ = harness.ports()
        np.testing.assert_array_equal(command, 0.0)
        assert "Formation Line (2)" in meshcat.GetButtonNames()
    finally:
        source.close()
    assert "Forward (W)" not in meshcat.GetButtonNames()
