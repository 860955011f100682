"""UDP MAVLink 2 links: one socket and pymavlink's codec, opened in one place.

:func:`open_udp_link` is where every vehicle link of the program is made (the simulated
vehicles' and the ground side's): it binds the socket (127.0.0.1 unless the caller names
another address, with a warning for anything but loopback) and hands the link to an optional
``signing`` object (anything with ``setup(link)``, e.g. :class:`LinkSigning`), which
configures MAVLink 2 signing on ``link.mav`` exactly as it would on a pymavlink ``mavutil``
connection (``link.mav``, ``link.setup_signing(...)`` have mavutil's names and signature).

A link has a fixed ``remote`` address (PX4's ``mavlink start -o PORT``) and/or replies to the
peers it has heard from; reading is non-blocking (:meth:`UdpLink.receive` drains the socket).
pymavlink is used through its MAVLink 2 dialect module directly (``dialects.v20``), which is
MAVLink 2 whatever ``MAVLINK20`` says, so importing this module has no global side effect.
"""

import dataclasses
import ipaddress
import logging
import re
import socket
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink

logger = logging.getLogger("drake_vrb.mavlink")

LOOPBACK = "127.0.0.1"
GROUND_SYSTEM_ID = 255  # what QGroundControl and MAVProxy use
GROUND_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER  # 190
RECEIVE_BUFFER = 4 << 20  # bytes asked of the kernel for each link's receive buffer
SIGNING_EPOCH = 1420070400  # 2015-01-01T00:00:00Z: MAVLink 2 signing timestamps count 10 us from here


def signing_timestamp(now=None):
    """The MAVLink 2 signing timestamp of wall time ``now`` (s since 1970, default now)."""
    return int(((time.time() if now is None else now) - SIGNING_EPOCH) * 1e5)


@dataclasses.dataclass
class LinkCounters:
    """Traffic of one link: messages and bytes each way, undecodable datagrams (bad CRC,
    truncated) and, with signing, rejected input by reason."""

    messages_in: int = 0
    messages_out: int = 0
    bytes_in: int = 0
    bytes_out: int = 0
    bad_data: int = 0
    send_errors: int = 0
    signed_accepted: int = 0
    unsigned_rejected: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_stream: int = 0


class UdpLink:
    """One UDP socket speaking MAVLink 2 (pymavlink's codec ``self.mav``).

    Args:
        sock: a bound UDP socket (made non-blocking here).
        remote: ``(host, port)`` to send everything to, or None.
        system_id, component_id: this end's MAVLink ids.
        reply_to_peers: also send to every address heard from (so ``udpout`` clients of a
            vehicle get answers, and a ground station reaches vehicles it listens to).
    """

    def __init__(self, sock, remote=None, *, system_id, component_id, reply_to_peers=True):
        sock.setblocking(False)
        self.sock = sock
        self.remote = None if remote is None else (remote[0], int(remote[1]))
        self.reply_to_peers = reply_to_peers
        self.peers = []
        self.mav = mavlink.MAVLink(None, srcSystem=int(system_id), srcComponent=int(component_id))
        # A corrupt or rejected datagram becomes a BAD_DATA message instead of an exception.
        self.mav.robust_parsing = True
        self.counters = LinkCounters()

    @property
    def local_address(self):
        return self.sock.getsockname()

    def fileno(self):
        return self.sock.fileno()

    def setup_signing(self, secret_key, sign_outgoing=True, allow_unsigned_callback=None,
                      initial_timestamp=None, link_id=None):
        """Configure MAVLink 2 signing on this link's codec, with the signature of pymavlink's
        ``mavfile.setup_signing`` (so a signing object written for mavutil connections works
        on these links too)."""
        signing = self.mav.signing
        signing.secret_key = bytes(secret_key)
        signing.sign_outgoing = bool(sign_outgoing)
        signing.allow_unsigned_callback = allow_unsigned_callback
        signing.link_id = 0 if link_id is None else int(link_id)
        if initial_timestamp is not None:
            signing.timestamp = int(initial_timestamp)

    def send(self, message, address=None):
        """Pack ``message`` (a pymavlink message object) once and send it to ``address``, or to
        the remote and every peer. Returns the number of bytes of one frame."""
        signing = self.mav.signing
        if signing.sign_outgoing:
            # Strictly increasing (pymavlink adds 1 per frame) and never behind the wall clock,
            # or a receiver that restarts would refuse the stream as more than 60 s old.
            signing.timestamp = max(signing.timestamp, signing_timestamp())
        buffer = message.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 0xFF
        targets = [address] if address is not None else self._destinations()
        for target in targets:
            try:
                self.sock.sendto(buffer, target)
            except OSError:
                # Nobody listening yet (ICMP port unreachable on loopback): like PX4, keep going.
                self.counters.send_errors += 1
                continue
            self.counters.messages_out += 1
            self.counters.bytes_out += len(buffer)
        return len(buffer)

    def _destinations(self):
        out = [self.remote] if self.remote is not None else []
        if self.reply_to_peers:
            out += [peer for peer in self.peers if peer != self.remote]
        return out

    def receive(self):
        """Every message waiting on the socket, as ``(message, sender address)`` pairs."""
        out = []
        while True:
            try:
                data, address = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return out
            except ConnectionRefusedError:
                continue  # the ICMP error of an earlier sendto, not data
            except OSError:
                return out  # closed
            self.counters.bytes_in += len(data)
            messages = self.mav.parse_buffer(data) or []
            good = [m for m in messages if m.get_type() != "BAD_DATA"]
            self.counters.bad_data += len(messages) - len(good)
            if good and self.reply_to_peers and address not in self.peers:
                self.peers.append(address)
            self.counters.messages_in += len(good)
            out.extend((message, address) for message in good)

    def close(self):
        self.sock.close()


def is_loopback(host):
    try:
        return ipaddress.ip_address(socket.gethostbyname(host)).is_loopback
    except (OSError, ValueError):
        return False


def open_udp_link(bind=(LOOPBACK, 0), remote=None, *, system_id, component_id, signing=None,
                  reply_to_peers=True, purpose="MAVLink link"):
    """Open a UDP MAVLink link: THE place where vehicle links are made.

    Args:
        bind: ``(host, port)`` to listen on; 127.0.0.1 unless the caller asks for more (any
            other address logs a warning saying who can then reach the link). Port 0 = any.
        remote: ``(host, port)`` to send to, or None (answer the peers heard from).
        system_id, component_id: this end's MAVLink ids.
        signing: None, or an object with ``setup(link)`` that configures MAVLink 2 signing.
        purpose: how messages name this link.
    Raises:
        OSError with the address when the port cannot be bound (taken ports fail loudly: no
        SO_REUSEADDR, so two programs never share one vehicle port by accident).
    """
    host, port = bind[0], int(bind[1])
    if not is_loopback(host):
        logger.warning("%s listens on %s:%d, beyond this computer: anyone on that network can "
                       "send it MAVLink messages (and fly the vehicles) unless signing is on; "
                       "use 127.0.0.1 with a tunnel or a router instead", purpose, host, port)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # Room for bursts: one ground port carries many vehicles (PX4 sends all instances above 9 to
    # one port), and a busy reader must not lose telemetry (the kernel caps it at rmem_max).
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER)
    try:
        sock.bind((host, port))
    except OSError as error:
        sock.close()
        raise OSError(error.errno, f"{purpose}: cannot bind UDP {host}:{port}: {error.strerror}") from None
    link = UdpLink(sock, remote, system_id=system_id, component_id=component_id,
                   reply_to_peers=reply_to_peers)
    if signing is not None:
        signing.setup(link)
    return link


_ENDPOINT = re.compile(r"^(udpin|udpout|udp)(?::/?/?)([^:/]*):(\d+)(?:-(\d+))?$")


@dataclasses.dataclass(frozen=True)
class UdpEndpoint:
    """``udpin:HOST:PORT`` (listen) or ``udpout:HOST:PORT`` (send to) with an optional port
    range ``PORT-LAST`` (one socket per port)."""

    mode: str
    host: str
    ports: tuple

    def __str__(self):
        last = f"-{self.ports[-1]}" if len(self.ports) > 1 else ""
        return f"{self.mode}:{self.host}:{self.ports[0]}{last}"


def parse_udp_endpoints(text):
    """Comma-separated UDP endpoints (see :class:`UdpEndpoint`; ``udp`` means ``udpin`` and a
    missing host 127.0.0.1, as in ``udpin::14540`` or MAVSDK's ``udpin://:14540``).

    Raises ValueError naming the bad part and the expected form.
    """
    endpoints = []
    for part in str(text).split(","):
        match = _ENDPOINT.match(part.strip())
        if not match:
            raise ValueError(f"vehicle endpoint {part.strip()!r}: expected udpin:HOST:PORT, "
                             f"udpout:HOST:PORT or a port range such as udpin:127.0.0.1:14540-14549")
        mode, host, first, last = match.groups()
        first, last = int(first), int(last or first)
        if not (0 < first <= last < 65536) or last - first > 1000:
            raise ValueError(f"vehicle endpoint {part.strip()!r}: ports must be 1..65535 with "
                             f"first <= last (at most 1000 ports)")
        endpoints.append(UdpEndpoint("udpout" if mode == "udpout" else "udpin", host or LOOPBACK,
                                     tuple(range(first, last + 1))))
    return endpoints
