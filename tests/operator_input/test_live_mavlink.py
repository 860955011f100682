"""The MAVLink MANUAL_CONTROL source against a real pymavlink sender."""

import time

import numpy as np
import pytest

from drake_vrb.operator_input import live
from drake_vrb.operator_input.live_mavlink import (
    MavlinkManualControlSource,
    import_mavutil,
    manual_control_to_command,
)

FORMATIONS = ["Trapezoid", "Line", "Pentagon", "Pyramid"]
H = live.DEFAULT_PERIOD


def test_manual_control_mapping_signs_ranges_and_invalid_axis_marker():
    command, ok = manual_control_to_command(1000, -500, 1000, 250)  # forward, left, full up, yaw right
    assert ok
    np.testing.assert_allclose(command, [-0.5, 1.0, -0.25, 1.0])
    command, ok = manual_control_to_command(0, 0, 500, 0)
    assert ok and np.all(command == 0)  # QGC's centre throttle = hold altitude
    command, ok = manual_control_to_command(32767, 32767, 32767, 32767)
    assert ok and np.all(command == 0)  # INT16_MAX = axis not provided
    assert not manual_control_to_command(1001, 0, 500, 0)[1]
    assert not manual_control_to_command(0, 0, -1, 0)[1]  # QGC throttle is 0..1000
    assert manual_control_to_command(0, 0, -1000, 0, "-1000..1000") == (pytest.approx([0, 0, 0, -1]), True)


# ---------------------------------------------------------------------------- MAVLink

def test_mavlink_manual_control_moves_goes_stale_and_returns_to_neutral(live_harness, free_udp_port):
    mavutil = import_mavutil()
    port = free_udp_port
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{port}",
                                        heartbeat_period=0.0)
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
    try:
        harness = live_harness(source)
        simulator = harness.simulator
        t = 0.0
        for k in range(32):  # 0.5 s of a ground station streaming at the tick rate
            buttons = 0b100 if k >= 20 else 0  # bit 2 -> formation 2 ("Pentagon")
            sender.mav.manual_control_send(1, 600, -300, 800, 200, buttons)
            time.sleep(0.002)
            t += H
            simulator.AdvanceTo(t)
        command, request, status = harness.ports()
        np.testing.assert_allclose(command, [-0.3, 0.6, -0.2, 0.6])
        np.testing.assert_array_equal(request, [1, 2])
        assert status[0] == 1 and source.messages_received(harness.context) == 32
        heartbeat = sender.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert heartbeat is not None and heartbeat.type == mavutil.mavlink.MAV_TYPE_QUADROTOR
        # Out-of-range messages are rejected and counted; the command is held.
        for _ in range(3):
            sender.mav.manual_control_send(1, 5000, 0, 500, 0, buttons)
        sender.mav.manual_control_send(7, 0, 0, 500, 0, 0)  # addressed to another vehicle
        time.sleep(0.02)
        t += H
        simulator.AdvanceTo(t)
        held, _, status = harness.ports()
        np.testing.assert_array_equal(held, command)
        assert status[2] == 3
        # The sender stops: stale after stale_timeout, neutral after the ramp.
        t_last = t - H
        simulator.AdvanceTo(t_last + source.stale_timeout + 2 * H)
        assert harness.ports()[2][0] == 0
        simulator.AdvanceTo(t_last + source.stale_timeout + source.neutral_ramp_time + 2 * H)
        np.testing.assert_array_equal(harness.ports()[0], 0.0)
        # It resumes when the stream returns.
        sender.mav.manual_control_send(1, -1000, 0, 500, 0, buttons)
        time.sleep(0.01)
        simulator.AdvanceTo(harness.root.get_time() + H)
        np.testing.assert_array_equal(harness.ports()[0], [0, -1.0, 0, 0])
    finally:
        source.close()
        sender.close()
