"""MAVLink connection strings: parsed and validated, loopback unless asked otherwise, a warning
when a port is exposed to the network, and pymavlink imported in MAVLink 2 mode.

Only these forms are accepted (pymavlink's ``mavlink_connection`` would also open log files,
multicast groups or a WebSocket server on every interface for other strings)::

    udpin:HOST:PORT    listen for UDP datagrams (replies go to the senders)
    udpout:HOST:PORT   send UDP datagrams to HOST:PORT (and hear its replies)
    tcpin:HOST:PORT    listen for one TCP connection
    tcp:HOST:PORT      connect to a TCP server
    serial:DEVICE[:BAUD]  a serial port, e.g. serial:/dev/ttyUSB0:57600 (default 57600 baud)

``HOST`` of a listening endpoint is an IPv4 address of this machine (``127.0.0.1``: loopback,
``0.0.0.0``: every interface) or ``localhost``; ports are 1..65535. A listening endpoint that is
not on loopback is *exposed*: anyone who can reach the machine can send to it, so the program
prints :func:`exposure_warning` for it.
"""

import dataclasses
import ipaddress
import os
import re

LOOPBACK = "127.0.0.1"
DEFAULT_BAUD = 57600
KINDS = ("udpin", "udpout", "tcpin", "tcp", "serial")
FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, tcpin:HOST:PORT, tcp:HOST:PORT or serial:DEVICE[:BAUD]"
_LABEL = r"[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
_HOSTNAME = re.compile(rf"^(?=.{{1,253}}$){_LABEL}(?:\.{_LABEL})*$")


class EndpointError(ValueError):
    """A connection string that is malformed or not allowed; the message says what is expected."""


def is_loopback(host):
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def check_listen_address(text, ipv6=True):
    """``text`` if it is an IP address to listen on (or ``localhost``), else EndpointError."""
    text = str(text).strip()
    if text == "localhost":
        return text
    try:
        address = ipaddress.ip_address(text)
    except ValueError:
        raise EndpointError(f"{text!r}: expected an IP address of this machine to listen on (127.0.0.1: "
                            f"loopback only, 0.0.0.0: every interface, or one interface's address)") from None
    if address.version == 6 and not ipv6:
        raise EndpointError(f"{text!r}: pymavlink's UDP and TCP links are IPv4 only; give an IPv4 address")
    if address.is_multicast:
        raise EndpointError(f"{text!r}: a multicast address cannot be listened on")
    return text


@dataclasses.dataclass(frozen=True)
class Endpoint:
    """A validated MAVLink endpoint (module docstring). ``str(endpoint)`` is its connection
    string; :meth:`connection_arguments` what pymavlink's ``mavlink_connection`` takes."""

    kind: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = DEFAULT_BAUD

    def __str__(self):
        if self.kind == "serial":
            return f"serial:{self.device}:{self.baud}"
        return f"{self.kind}:{self.host}:{self.port}"

    @property
    def listens(self):
        return self.kind in ("udpin", "tcpin")

    @property
    def exposed(self):
        """Listening on an address other machines can reach."""
        return self.listens and not is_loopback(self.host)

    def connection_arguments(self):
        """``(device, keyword arguments)`` for ``mavutil.mavlink_connection``."""
        if self.kind == "serial":
            return self.device, {"baud": self.baud}
        return f"{self.kind}:{self.host}:{self.port}", {}


def parse_endpoint(text):
    """The :class:`Endpoint` of a connection string (module docstring); EndpointError names the
    problem and the accepted forms."""
    text = str(text).strip()
    kind, _, rest = text.partition(":")
    if kind == "udp":  # pymavlink's legacy spelling of udpin
        kind = "udpin"
    if kind not in KINDS or not rest:
        raise EndpointError(f"MAVLink endpoint {text!r}: expected {FORMS}")
    if kind == "serial":
        device, baud = rest, DEFAULT_BAUD
        head, separator, tail = rest.rpartition(":")
        if separator and tail.isdigit():
            device, baud = head, int(tail)
        if not (os.path.isabs(device) or re.fullmatch(r"COM\d+", device)):
            raise EndpointError(f"MAVLink endpoint {text!r}: expected serial:DEVICE[:BAUD] with a device path "
                                f"such as /dev/ttyUSB0")
        if not 50 <= baud <= 10_000_000:
            raise EndpointError(f"MAVLink endpoint {text!r}: baud rate {baud} out of range")
        return Endpoint("serial", device=device, baud=baud)
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 1 <= int(port) <= 65535:
        raise EndpointError(f"MAVLink endpoint {text!r}: expected {kind}:HOST:PORT with a port in 1..65535")
    if kind in ("udpin", "tcpin"):
        try:
            check_listen_address(host, ipv6=False)
        except EndpointError as error:
            raise EndpointError(f"MAVLink endpoint {text!r}: {error}") from None
    elif not (_HOSTNAME.match(host) or _is_ipv4(host)):
        raise EndpointError(f"MAVLink endpoint {text!r}: {host!r} is not an IPv4 address or a host name")
    return Endpoint(kind, host=host, port=int(port))


def _is_ipv4(text):
    try:
        return ipaddress.ip_address(text).version == 4
    except ValueError:
        return False


def listen_endpoint(port, listen=None, kind="udpin"):
    """The endpoint listening on ``port``: on loopback unless ``listen`` names an address."""
    host = LOOPBACK if listen is None else check_listen_address(listen, ipv6=False)
    return parse_endpoint(f"{kind}:{host}:{port}")


def exposure_warning(what, address, anyone_can, instead):
    """The warning printed when ``what`` (e.g. "MAVLink operator input") listens on a
    non-loopback ``address``: what ``anyone_can`` then do and what to do ``instead``."""
    everywhere = address.split(":")[0] in ("0.0.0.0", "", "*", "[::]")
    where = "on every network interface" if everywhere else "on a network interface"
    return (f"warning: {what} listens on {address} {where}, without loopback protection: anyone who can "
            f"reach this machine can {anyone_can}. {instead}")


def import_mavutil():
    """pymavlink's ``mavutil`` in MAVLink 2 mode: pymavlink picks its wire protocol from the
    MAVLINK20 environment variable when it is first imported, so import it through this."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil
    return mavutil
