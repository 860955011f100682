"""UDP MAVLink links: loopback by default, taken ports refused, the signing hook called, traffic
counted, endpoints parsed."""

import logging
import select
import socket

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import LOOPBACK, is_loopback, open_udp_link, parse_udp_endpoints


def receive(link, timeout=2.0):
    """What arrives on ``link`` within ``timeout`` s (waits for the first datagram)."""
    select.select([link.sock], [], [], timeout)
    return link.receive()


def heartbeat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def test_links_bind_to_loopback_by_default_and_exchange_messages():
    a = open_udp_link(system_id=1, component_id=1)
    b = open_udp_link(remote=a.local_address, system_id=255, component_id=190)
    try:
        assert a.local_address[0] == LOOPBACK and b.local_address[0] == LOOPBACK
        size = b.send(heartbeat())
        assert size == 21  # a MAVLink 2 HEARTBEAT frame: 12 header/CRC + 9 payload bytes
        (message, address), = receive(a)
        assert message.get_type() == "HEARTBEAT" and message.get_srcSystem() == 255
        assert address == b.local_address and a.peers == [b.local_address]
        a.send(heartbeat())  # a link with no remote answers the peers it heard from
        assert a.counters.messages_out == 1 and b.counters.messages_out == 1
        assert a.counters.messages_in == 1 and a.counters.bytes_in == size
    finally:
        a.close()
        b.close()


def test_a_taken_port_fails_loudly_and_garbage_is_counted(free_udp_port):
    a = open_udp_link((LOOPBACK, free_udp_port), system_id=1, component_id=1)
    try:
        with pytest.raises(OSError, match=f"vehicle link.*127.0.0.1:{free_udp_port}"):
            open_udp_link((LOOPBACK, free_udp_port), system_id=2, component_id=1, purpose="vehicle link")
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            frame = bytearray(heartbeat().pack(mavlink.MAVLink(None, 9, 1)))
            frame[-1] ^= 0xFF  # a bad CRC
            s.sendto(bytes(frame), a.local_address)
            s.sendto(b"\xfd\x09 not mavlink at all", a.local_address)
        assert receive(a) == [] and a.counters.bad_data >= 1
    finally:
        a.close()


def test_exposed_address_warns_and_signing_hook_is_called(caplog):
    calls = []

    class Hook:
        def setup(self, link):
            calls.append(link)

    with caplog.at_level(logging.WARNING, logger="drake_vrb.mavlink"):
        link = open_udp_link(("0.0.0.0", 0), system_id=1, component_id=1, signing=Hook(), purpose="test link")
    try:
        assert calls == [link]
        assert "test link listens on 0.0.0.0" in caplog.text and "anyone on that network" in caplog.text
    finally:
        link.close()
    assert is_loopback("127.0.0.1") and is_loopback("localhost") and not is_loopback("0.0.0.0")


def test_endpoint_strings():
    (a,), (b, c) = parse_udp_endpoints("udpin:127.0.0.1:14540-14549"), parse_udp_endpoints(
        "udpout:10.0.0.5:14580, udp://:14550")
    assert a.mode == "udpin" and a.ports == tuple(range(14540, 14550)) and str(a) == "udpin:127.0.0.1:14540-14549"
    assert (b.mode, b.host, b.ports) == ("udpout", "10.0.0.5", (14580,))
    assert (c.mode, c.host, c.ports) == ("udpin", "127.0.0.1", (14550,))
    for bad in ("tcp:127.0.0.1:5760", "udpin:127.0.0.1", "udpin:127.0.0.1:14549-14540", "udpin:1.2.3.4:70000"):
        with pytest.raises(ValueError, match="vehicle endpoint"):
            parse_udp_endpoints(bad)
