"""MAVLink connection strings: the accepted forms, loopback by default, exposure."""

import pytest

from drake_vrb.mavlink.endpoints import (
    EndpointError,
    exposure_warning,
    import_mavutil,
    listen_endpoint,
    parse_endpoint,
)


@pytest.mark.parametrize("text, expected, listens, exposed", [
    ("udpin:127.0.0.1:14550", "udpin:127.0.0.1:14550", True, False),
    ("udp:0.0.0.0:14550", "udpin:0.0.0.0:14550", True, True),  # pymavlink's legacy spelling
    ("udpin:localhost:14550", "udpin:localhost:14550", True, False),
    ("udpin:192.168.1.20:14550", "udpin:192.168.1.20:14550", True, True),
    ("udpout:qgc.local:14550", "udpout:qgc.local:14550", False, False),
    ("tcpin:127.0.0.1:5760", "tcpin:127.0.0.1:5760", True, False),
    ("tcp:10.0.0.2:5760", "tcp:10.0.0.2:5760", False, False),
    ("serial:/dev/ttyUSB0", "serial:/dev/ttyUSB0:57600", False, False),
    ("serial:/dev/ttyACM0:921600", "serial:/dev/ttyACM0:921600", False, False),
])
def test_accepted_endpoints(text, expected, listens, exposed):
    endpoint = parse_endpoint(text)
    assert (str(endpoint), endpoint.listens, endpoint.exposed) == (expected, listens, exposed)


@pytest.mark.parametrize("text, message", [
    ("", "expected udpin:HOST:PORT"),
    ("log.tlog", "expected udpin:HOST:PORT"),  # pymavlink would open (or create) a log file
    ("wsserver:0.0.0.0:8080", "expected udpin:HOST:PORT"),  # a WebSocket server on every interface
    ("mcast:", "expected udpin:HOST:PORT"),
    ("udpin:127.0.0.1:0", "port in 1..65535"),
    ("udpin:127.0.0.1:70000", "port in 1..65535"),
    ("udpin:127.0.0.1", "port in 1..65535"),
    ("udpin:::1:14550", "IPv4 only"),
    ("udpin:example.com:14550", "expected an IP address of this machine"),
    ("udpin:224.0.0.1:14550", "multicast"),
    ("udpout:bad_host!:14550", "not an IPv4 address or a host name"),
    ("serial:ttyUSB0", "device path"),
    ("serial:/dev/ttyUSB0:5", "baud rate"),
])
def test_refused_endpoints_say_what_is_expected(text, message):
    with pytest.raises(EndpointError, match=message):
        parse_endpoint(text)


def test_listening_is_on_loopback_unless_asked():
    assert str(listen_endpoint(14550)) == "udpin:127.0.0.1:14550" and not listen_endpoint(14550).exposed
    assert listen_endpoint(14550, "0.0.0.0").exposed
    warning = exposure_warning("the MAVLink operator input", "0.0.0.0:14550", "fly the swarm", "Sign it.")
    assert "on every network interface" in warning and "anyone who can reach this machine can fly the swarm" in warning


def test_pymavlink_speaks_mavlink_2():
    assert import_mavutil().mavlink.WIRE_PROTOCOL_VERSION == "2.0"
