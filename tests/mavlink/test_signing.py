"""MAVLink 2 signing between real pymavlink endpoints on loopback: a signed sender is heard, an
unsigned, wrongly signed, replayed or stale one is not (and is counted), a forged future
timestamp cannot lock out the genuine sender, our timestamps follow the clock; key files."""

import os
import socket
import time

import pytest

from drake_vrb.mavlink.endpoints import import_mavutil
from drake_vrb.mavlink.signing import (
    SignedLink,
    SigningKeyError,
    load_signing_key,
    timestamp_now,
)

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))


@pytest.fixture
def link(free_udp_port):
    """A receiver with a SignedLink on loopback and a function making senders to it."""
    mavutil = import_mavutil()
    receiver = mavutil.mavlink_connection(f"udpin:127.0.0.1:{free_udp_port}", source_system=1)
    signed = SignedLink(receiver, KEY)
    senders = []

    def sender(key=None, system=255):
        connection = mavutil.mavlink_connection(f"udpout:127.0.0.1:{free_udp_port}", source_system=system)
        if key is not None:  # pymavlink's own signing: the peer is not ours
            connection.setup_signing(key, sign_outgoing=True)
        senders.append(connection)
        return connection

    yield signed, sender, free_udp_port
    for connection in [receiver, *senders]:
        connection.close()


def drain(connection, wait=0.05):
    """Types of the messages received within ``wait`` s."""
    time.sleep(wait)
    types = []
    while (message := connection.recv_msg()) is not None:
        types.append(message.get_type())
    return types


def manual_control(connection, x=500):
    connection.mav.manual_control_send(1, x, 0, 500, 0, 0)


def test_a_signed_sender_is_heard_and_the_others_are_refused_and_counted(link):
    signed, sender, _ = link
    manual_control(sender(KEY))
    assert drain(signed.connection) == ["MANUAL_CONTROL"]
    manual_control(sender())  # unsigned
    manual_control(sender(OTHER_KEY))  # another key
    assert drain(signed.connection) == ["BAD_DATA", "BAD_DATA"]
    counters = signed.counters
    assert (counters.accepted, counters.unsigned, counters.bad_signature) == (1, 1, 1) and counters.rejected == 2


def test_mavlink_1_frames_count_as_unsigned(link):
    signed, sender, _ = link
    connection = sender(KEY)
    connection.mav.manual_control_send(1, 0, 0, 500, 0, 0, force_mavlink1=True)
    assert drain(signed.connection) == ["BAD_DATA"] and signed.counters.unsigned == 1


def test_a_replayed_packet_is_refused(link):
    signed, sender, port = link
    connection = sender(KEY)
    packet = connection.mav.manual_control_encode(1, 900, 0, 500, 0, 0).pack(connection.mav)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.sendto(packet, ("127.0.0.1", port))
        assert drain(signed.connection) == ["MANUAL_CONTROL"]
        raw.sendto(packet, ("127.0.0.1", port))  # the same bytes, captured and sent again
        assert drain(signed.connection) == ["BAD_DATA"]
    assert signed.counters.replayed == 1
    # The sender's next packet (a newer timestamp) is heard again.
    manual_control(connection)
    assert drain(signed.connection) == ["MANUAL_CONTROL"]


def test_a_new_stream_more_than_a_minute_old_is_refused(link):
    signed, sender, _ = link
    connection = sender(KEY)
    connection.mav.signing.timestamp = timestamp_now() - 120 * 100_000  # recorded two minutes ago
    manual_control(connection)
    assert drain(signed.connection) == ["BAD_DATA"] and signed.counters.stale_stream == 1


def test_a_forged_future_timestamp_does_not_lock_out_the_genuine_sender(link):
    """pymavlink's own check records a stream's timestamp before verifying the signature: one
    forged packet stamped far in the future would make the real sender look replayed."""
    signed, sender, port = link
    connection = sender(KEY)
    packet = bytearray(connection.mav.manual_control_encode(1, 0, 0, 500, 0, 0).pack(connection.mav))
    packet[-12:-6] = (2 ** 48 - 1).to_bytes(6, "little")  # the attacker cannot re-sign it
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as raw:
        raw.sendto(bytes(packet), ("127.0.0.1", port))
    assert drain(signed.connection) == ["BAD_DATA"] and signed.counters.bad_signature == 1
    manual_control(connection)
    assert drain(signed.connection) == ["MANUAL_CONTROL"]


def test_our_signed_messages_are_heard_by_pymavlink_with_increasing_timestamps_near_now(link):
    signed, sender, _ = link
    peer = sender(KEY)
    manual_control(peer)  # the receiver learns where to reply
    drain(signed.connection)
    stamps = []
    for _ in range(5):
        signed.connection.mav.heartbeat_send(2, 0, 0, 0, 4)
        time.sleep(0.01)
        message = peer.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        assert message is not None and message.get_signed()
        stamps.append(int.from_bytes(bytes(message.get_msgbuf()[-12:-6]), "little"))
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert abs(stamps[-1] - timestamp_now()) < 100_000  # within a second of the clock


def write_key(tmp_path, content, mode=0o600, name="swarm.key"):
    path = tmp_path / name
    path.write_bytes(content)
    os.chmod(path, mode)
    return path


def test_key_files(tmp_path):
    assert load_signing_key(write_key(tmp_path, KEY.hex().encode() + b"\n")) == KEY
    assert load_signing_key(write_key(tmp_path, KEY, name="raw.key")) == KEY
    px4 = KEY + (123456).to_bytes(8, "little")  # PX4's mavlink-signing-key.bin
    assert load_signing_key(write_key(tmp_path, px4, name="mavlink-signing-key.bin")) == KEY


@pytest.mark.parametrize("content, mode, message", [
    (KEY.hex().encode(), 0o644, r"group or others may access it \(mode -rw-r--r--\).*chmod 600"),
    (KEY.hex().encode(), 0o640, r"group or others may access it"),
    (KEY.hex().encode(), 0o602, r"group or others may access it"),
    (b"secret", 0o600, r"expected 64 hexadecimal digits"),
    (b"00" * 32, 0o600, r"all-zero key turns signing off"),
    (b"x" * 10000, 0o600, r"is not a key file"),
])
def test_unusable_key_files_are_refused(tmp_path, content, mode, message):
    with pytest.raises(SigningKeyError, match=message):
        load_signing_key(write_key(tmp_path, content, mode))


def test_a_missing_key_file_is_named(tmp_path):
    with pytest.raises(SigningKeyError, match=r"missing\.key: cannot read: No such file"):
        load_signing_key(tmp_path / "missing.key")
