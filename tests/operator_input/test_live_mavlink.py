"""The MAVLink MANUAL_CONTROL source against a real pymavlink sender."""

import os
import socket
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


# ---------------------------------------------------------------------------- who may fly

class Stations:
    """Ground stations on loopback, each a pymavlink connection with its own system id."""

    def __init__(self, port):
        self.mavutil = import_mavutil()
        self.port = port
        self.connections = {}

    def __call__(self, system, key=None):
        if system not in self.connections:
            connection = self.mavutil.mavlink_connection(f"udpout:127.0.0.1:{self.port}", source_system=system)
            if key is not None:
                connection.setup_signing(key, sign_outgoing=True)
            self.connections[system] = connection
        return self.connections[system]

    def close(self):
        for connection in self.connections.values():
            connection.close()


def tick(harness, sends=()):
    """Send ``(connection, x, buttons)`` MANUAL_CONTROLs, then advance the harness one period."""
    for connection, x, buttons in sends:
        connection.mav.manual_control_send(1, x, 0, 500, 0, buttons)
    time.sleep(0.003)
    harness.simulator.AdvanceTo(harness.root.get_time() + H)
    return harness.ports()


@pytest.fixture
def stations(free_udp_port):
    peers = Stations(free_udp_port)
    yield peers
    peers.close()


def test_two_senders_one_operator_and_buttons_per_sender(live_harness, stations):
    """A holds bit 0, B holds bit 1 and sends the opposite stick, interleaved at every tick: only
    A flies (it was first), A's held button is one press (not one per message), B's messages are
    counted; when A goes silent B takes over after stale_timeout without a fake press."""
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{stations.port}",
                                        heartbeat_period=0.0)
    a, b = stations(255), stations(200)
    try:
        harness = live_harness(source)
        tick(harness, [(a, 600, 0b01)])
        for _ in range(40):
            command, request, status = tick(harness, [(b, -600, 0b10), (a, 600, 0b01)])
            assert command[1] == pytest.approx(0.6)
        np.testing.assert_array_equal(request, [1, 0])  # one press of bit 0: formation 0
        report = source.input_report(harness.context)
        assert report["other_sender"] == 40 and report["owner"] == {"system_id": 255, "component_id": 0}
        assert report["rejected"] == 40 == status[2]
        # A goes silent; B (bit 1 still held) takes over once A is stale.
        for _ in range(int(source.stale_timeout / H) + 2):
            command, request, _ = tick(harness, [(b, -600, 0b10)])
        assert command[1] == pytest.approx(-0.6)
        np.testing.assert_array_equal(request, [1, 0])  # B's held bit was not a new press
        report = source.input_report(harness.context)
        assert report["owner"]["system_id"] == 200 and report["owner_changes"] == 1
    finally:
        source.close()


def test_the_swarms_own_system_id_and_ids_off_the_allow_list_are_refused(live_harness, stations):
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{stations.port}",
                                        allowed_system_ids=[200])
    try:
        harness = live_harness(source)
        for _ in range(5):
            command, _, _ = tick(harness, [(stations(1), 900, 0), (stations(255), -900, 0), (stations(200), 300, 0)])
        assert command[1] == pytest.approx(0.3)
        report = source.input_report(harness.context)
        assert (report["own_system_id"], report["not_allowed"], report["rejected"]) == (5, 5, 10)
        assert report["allowed_system_ids"] == [200]
    finally:
        source.close()
    with pytest.raises(ValueError, match="the swarm's own system id"):
        MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{stations.port}", allowed_system_ids=[1])


def test_with_a_signing_key_only_signed_input_flies_and_replays_are_refused(live_harness, stations):
    key = bytes(range(32))
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{stations.port}", signing_key=key)
    signed, unsigned = stations(255, key), stations(200)
    try:
        harness = live_harness(source)
        command, _, _ = tick(harness, [(unsigned, -900, 0)])
        assert command[1] == 0.0  # an unsigned operator is not obeyed
        command, _, _ = tick(harness, [(signed, 400, 0)])
        assert command[1] == pytest.approx(0.4)
        packet = signed.mav.manual_control_encode(1, 1000, 0, 500, 0, 0).pack(signed.mav)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            raw.sendto(packet, ("127.0.0.1", stations.port))
            command, _, _ = tick(harness)
            assert command[1] == pytest.approx(1.0)
            tick(harness, [(signed, 400, 0)])
            raw.sendto(packet, ("127.0.0.1", stations.port))  # replayed: full forward again
            command, _, status = tick(harness)
        assert command[1] == pytest.approx(0.4)
        report = source.input_report(harness.context)
        assert (report["signed"], report["unsigned"], report["replayed"]) == (True, 1, 1)
        assert report["rejected"] == 2 == status[2]
    finally:
        source.close()


def test_garbage_datagrams_are_counted_and_cannot_swallow_the_next_packet(live_harness, stations):
    """The last datagram is a MAVLink 2 header announcing a 255-byte payload, and nothing else:
    pymavlink's stream parser would take the next genuine packet as its payload."""
    source = MavlinkManualControlSource(FORMATIONS, endpoint=f"udpin:127.0.0.1:{stations.port}")
    try:
        harness = live_harness(source)
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
            for payload in (b"\xfd" + bytes(300), os.urandom(512), b"\xfe\x09" + bytes(20), b"\xfd\xff" + bytes(5)):
                raw.sendto(payload, ("127.0.0.1", stations.port))
        tick(harness, [(stations(255), 700, 0)])
        command, _, status = tick(harness)  # (the poll at t runs when the simulation passes t)
        assert command[1] == pytest.approx(0.7)
        assert source.input_report(harness.context)["malformed"] >= 3 and status[2] >= 3
    finally:
        source.close()


def test_the_default_endpoint_listens_on_loopback_only(free_udp_port, bound_addresses):
    from drake_vrb.mavlink.endpoints import listen_endpoint

    source = MavlinkManualControlSource(FORMATIONS, endpoint=str(listen_endpoint(free_udp_port)))
    try:
        assert bound_addresses(free_udp_port, "udp") == ["127.0.0.1"]
    finally:
        source.close()
    exposed = MavlinkManualControlSource(FORMATIONS, endpoint=str(listen_endpoint(free_udp_port, "0.0.0.0")))
    try:
        assert bound_addresses(free_udp_port, "udp") == ["0.0.0.0"] and exposed.endpoint.exposed
    finally:
        exposed.close()
