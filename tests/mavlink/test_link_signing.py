"""MAVLink 2 signing on a link: a signed sender is heard, unsigned, wrongly signed and replayed
frames are refused and counted, a forged future timestamp cannot lock the sender out, and key
files readable by others are refused."""

import hashlib
import os
import select

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.mavlink.link import open_udp_link, signing_timestamp
from drake_vrb.mavlink.link_signing import LinkSigning, read_key_file, write_key_file

KEY = hashlib.sha256(b"drake-vrb test key").digest()
OTHER_KEY = hashlib.sha256(b"someone else").digest()


def arm_command():
    return mavlink.MAVLink_command_long_message(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)


def delivered(link, timeout=0.3):
    out = []
    while select.select([link.sock], [], [], timeout)[0]:
        out += [message for message, _ in link.receive()]
        timeout = 0.05
    return out


@pytest.fixture
def pair():
    vehicle = open_udp_link(system_id=1, component_id=1, signing=LinkSigning(KEY))
    sender = open_udp_link(remote=vehicle.local_address, system_id=255, component_id=190)
    yield vehicle, sender
    vehicle.close()
    sender.close()


def test_signed_sender_is_heard_and_its_frames_are_signed(pair):
    vehicle, sender = pair
    LinkSigning(KEY).setup(sender)
    for _ in range(3):
        sender.send(arm_command())
    got = delivered(vehicle)
    assert len(got) == 3 and all(m.get_signed() for m in got)
    assert vehicle.counters.signed_accepted == 3 and vehicle.counters.unsigned_rejected == 0
    # The reply is signed too, and a keyed receiver accepts it.
    vehicle.send(mavlink.MAVLink_command_ack_message(400, 0, 0, 0, 255, 190), sender.local_address)
    (ack,) = delivered(sender)
    assert ack.get_signed() and len(ack.get_msgbuf()) == 10 + 10 + 2 + 13  # header, payload, CRC, signature


def test_unsigned_wrong_key_and_replayed_frames_are_refused_and_counted(pair):
    vehicle, sender = pair
    for _ in range(2):
        sender.send(arm_command())  # unsigned
    assert delivered(vehicle) == [] and vehicle.counters.unsigned_rejected == 2
    LinkSigning(OTHER_KEY).setup(sender)
    sender.send(arm_command())
    assert delivered(vehicle) == [] and vehicle.counters.bad_signature == 1
    LinkSigning(KEY).setup(sender)
    frame = arm_command().pack(sender.mav)
    for _ in range(3):  # the same signed bytes three times: only the first counts
        sender.sock.sendto(frame, vehicle.local_address)
    assert len(delivered(vehicle)) == 1 and vehicle.counters.replayed == 2


def test_a_forged_future_timestamp_does_not_lock_out_the_real_sender(pair):
    vehicle, sender = pair
    attacker = open_udp_link(remote=vehicle.local_address, system_id=255, component_id=190)
    try:
        LinkSigning(OTHER_KEY).setup(attacker)
        attacker.mav.signing.timestamp = signing_timestamp() + 3600 * 100000  # an hour ahead
        attacker.mav.signing.sign_outgoing = True
        attacker.sock.sendto(arm_command().pack(attacker.mav), vehicle.local_address)
        assert delivered(vehicle) == []
        LinkSigning(KEY).setup(sender)
        sender.send(arm_command())
        assert len(delivered(vehicle)) == 1  # pymavlink's own check would refuse this as "old"
    finally:
        attacker.close()


def test_old_new_streams_are_refused_but_unsigned_can_be_allowed_and_counted():
    vehicle = open_udp_link(system_id=1, component_id=1, signing=LinkSigning(KEY, allow_unsigned=True))
    sender = open_udp_link(remote=vehicle.local_address, system_id=255, component_id=190)
    try:
        sender.send(arm_command())
        assert len(delivered(vehicle)) == 1 and vehicle.counters.unsigned_rejected == 0
        assert vehicle.mav.signing.unsigned_count == 1
        LinkSigning(KEY).setup(sender)
        frame_mav = sender.mav
        frame_mav.signing.timestamp = signing_timestamp() - 120 * 100000  # two minutes behind
        sender.sock.sendto(arm_command().pack(frame_mav), vehicle.local_address)
        assert delivered(vehicle) == [] and vehicle.counters.stale_stream == 1
    finally:
        vehicle.close()
        sender.close()


def test_key_files(tmp_path):
    path = write_key_file(tmp_path / "key", KEY)
    assert oct(path.stat().st_mode & 0o777) == "0o600" and read_key_file(path) == KEY
    passphrase = tmp_path / "passphrase"
    passphrase.write_text("drake-vrb test key\n")
    os.chmod(passphrase, 0o600)
    assert read_key_file(passphrase) == KEY  # MAVProxy's "signing setup PASSPHRASE" key
    os.chmod(passphrase, 0o644)
    with pytest.raises(ValueError, match=r"group or others may access it.*chmod 600"):
        read_key_file(passphrase)
    with pytest.raises(ValueError, match="cannot read"):
        read_key_file(tmp_path / "missing")
    with pytest.raises(ValueError, match="32 bytes"):
        LinkSigning(b"short")
