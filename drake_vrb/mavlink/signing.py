"""MAVLink 2 message signing on a pymavlink connection: key files, signed links, and counters of
what was rejected.

A signed MAVLink 2 packet carries a 13-byte trailer: the link id, a 48-bit timestamp (10 us
units since 2015-01-01 UTC) and the first 6 bytes of SHA-256(secret key + packet + link id +
timestamp). Signing authenticates the sender (it holds the key) and, with the timestamps,
rejects replays; it does not encrypt (docs/security.md).

* :func:`load_signing_key` reads a key file and refuses one that group or others may read.
* :class:`SignedLink` sets up pymavlink's signing on a connection (``mavutil.mavfile``):
  outgoing messages are signed with timestamps that strictly increase on the link and follow
  the wall clock; an incoming message is accepted only if its signature is valid and its
  timestamp is newer than the last one accepted from its stream (link id, system id,
  component id) -- for a stream not seen yet, not more than a minute older than ours, as the
  MAVLink signing rules say. Everything else is rejected and counted
  (:class:`SigningCounters`); pymavlink then returns a ``BAD_DATA`` message in its place.

Departure from pymavlink's own check (``MAVLink.check_signature``): pymavlink stores a
stream's timestamp *before* it verifies the signature, so one forged packet with a far-future
timestamp would make every later genuine packet of that stream look replayed (a denial of
service). :class:`SignedLink` verifies first and records only authenticated timestamps.
"""

import dataclasses
import hashlib
import hmac
import os
import stat
import sys
import time

KEY_SIZE = 32
EPOCH_2015 = 1420070400  # s, the signing timestamps' origin (Unix time of 2015-01-01 UTC)
NEW_STREAM_WINDOW = 60 * 100_000  # 10 us units: a new stream may lag our clock by one minute
PX4_KEY_FILE_SIZE = 40  # PX4's mavlink-signing-key.bin: the key, then a uint64 timestamp
MAKE_A_KEY = ("make one with: python3 -c \"import secrets; print(secrets.token_hex(32))\" > KEYFILE; "
              "chmod 600 KEYFILE (or from a passphrase, as QGroundControl and MAVProxy do: "
              "printf %s 'PASSPHRASE' | sha256sum | cut -c1-64 > KEYFILE)")


class SigningKeyError(ValueError):
    """A key file that cannot be used; the message names the file and what to do."""


def load_signing_key(path):
    """The 32-byte secret in the key file ``path``: 64 hexadecimal digits (whitespace around
    them ignored), 32 raw bytes, or PX4's 40-byte ``mavlink-signing-key.bin``. Refused: a file
    group or others may access (``chmod 600``), an all-zero key (MAVLink's "signing off"), any
    other content."""
    name = os.fspath(path)
    try:
        info = os.stat(name)
    except OSError as error:
        raise SigningKeyError(f"signing key {name}: cannot read: {error.strerror or error}") from None
    if not stat.S_ISREG(info.st_mode):
        raise SigningKeyError(f"signing key {name}: not a regular file")
    if info.st_mode & 0o077:
        raise SigningKeyError(f"signing key {name}: group or others may access it (mode "
                              f"{stat.filemode(info.st_mode)}); a key others can read signs for them too: "
                              f"chmod 600 {name}")
    if info.st_size > 4096:
        raise SigningKeyError(f"signing key {name}: {info.st_size} bytes is not a key file")
    try:
        with open(name, "rb") as f:
            raw = f.read(4097)
    except OSError as error:
        raise SigningKeyError(f"signing key {name}: cannot read: {error.strerror or error}") from None
    key = None
    text = raw.strip()
    if len(text) == 2 * KEY_SIZE and all(c in b"0123456789abcdefABCDEF" for c in text):
        key = bytes.fromhex(text.decode("ascii"))
    elif len(raw) == KEY_SIZE:
        key = raw
    elif len(raw) == PX4_KEY_FILE_SIZE:
        key = raw[:KEY_SIZE]
    if key is None:
        raise SigningKeyError(f"signing key {name}: expected 64 hexadecimal digits (a 32-byte key), 32 raw "
                              f"bytes or PX4's 40-byte mavlink-signing-key.bin; {MAKE_A_KEY}")
    if key == bytes(KEY_SIZE):
        raise SigningKeyError(f"signing key {name}: an all-zero key turns signing off in MAVLink; {MAKE_A_KEY}")
    return key


def verify_signature(signing, key, msgbuf, src_system, src_component):
    """The verify-first check of one signed packet ``msgbuf`` against pymavlink's ``signing``
    state: None if its signature is valid and its timestamp fresh (then recorded), else the
    reason (``"bad_signature"``, ``"replayed"``, ``"stale_stream"``). Only authenticated
    timestamps are ever recorded (module docstring)."""
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return "bad_signature"
    stream = (link_id, src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None and timestamp <= last:
        return "replayed"
    if last is None and timestamp + NEW_STREAM_WINDOW < signing.timestamp:
        return "stale_stream"
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return None


def timestamp_now():
    """The current signing timestamp: 10 us units since 2015-01-01 UTC."""
    return int((max(time.time(), EPOCH_2015) - EPOCH_2015) * 100_000)


@dataclasses.dataclass
class SigningCounters:
    """Incoming messages of a signed link: ``accepted`` (valid signature, fresh timestamp),
    ``unsigned`` (no signature, or MAVLink 1), ``unsigned_allowed`` (unsigned but of an allowed
    type), ``bad_signature`` (wrong key or altered), ``replayed`` (a timestamp not newer than
    the last of its stream), ``stale_stream`` (a new stream more than a minute behind)."""

    accepted: int = 0
    unsigned: int = 0
    unsigned_allowed: int = 0
    bad_signature: int = 0
    replayed: int = 0
    stale_stream: int = 0

    @property
    def rejected(self):
        return self.unsigned + self.bad_signature + self.replayed + self.stale_stream

    def as_dict(self):
        return {**dataclasses.asdict(self), "rejected": self.rejected}


class SignedLink:
    """MAVLink 2 signing on the pymavlink connection ``connection`` (module docstring).

    Args:
        connection: a ``mavutil.mavfile`` (from ``mavutil.mavlink_connection``), MAVLink 2.
        key: the 32-byte secret (:func:`load_signing_key`).
        link_id: this link's id in outgoing signatures (0..255; one per physical link).
        allow_unsigned: message names accepted without a signature (e.g. ``("RADIO_STATUS",)``
            for SiK radios); none by default.

    ``counters`` (:class:`SigningCounters`) count the incoming messages; rejected ones reach the
    caller as pymavlink ``BAD_DATA`` messages.
    """

    def __init__(self, connection, key, link_id=0, allow_unsigned=()):
        if len(key) != KEY_SIZE:
            raise SigningKeyError(f"signing key: expected {KEY_SIZE} bytes, got {len(key)}")
        if not 0 <= int(link_id) <= 255:
            raise ValueError(f"link_id: expected 0..255, got {link_id}")
        self.connection = connection
        self.counters = SigningCounters()
        self._key = bytes(key)
        self._pending = None  # why check_signature refused the packet being decoded
        mav = connection.mav
        dialect = sys.modules[type(mav).__module__]  # the pymavlink dialect of the connection
        unknown = [name for name in allow_unsigned if not hasattr(dialect, f"MAVLINK_MSG_ID_{name}")]
        if unknown:
            raise ValueError(f"allow_unsigned: unknown MAVLink messages {unknown}")
        self._allowed_ids = {getattr(dialect, f"MAVLINK_MSG_ID_{name}") for name in allow_unsigned}
        connection.setup_signing(self._key, sign_outgoing=True, allow_unsigned_callback=self._allow_unsigned,
                                 initial_timestamp=timestamp_now(), link_id=int(link_id))
        mav.robust_parsing = True  # a rejected packet becomes a BAD_DATA message, not an exception
        mav.check_signature = self._check_signature  # verify first, then record the timestamp
        send = mav.send

        def send_with_current_time(*args, **kwargs):
            self.sync_clock()
            return send(*args, **kwargs)
        mav.send = send_with_current_time

    @property
    def signing(self):
        return self.connection.mav.signing

    def sync_clock(self):
        """Advance the link's timestamp to the wall clock (never back): outgoing timestamps
        then follow real time, so a peer that starts listening later accepts them, and the
        one-minute window for new incoming streams is measured from now."""
        self.signing.timestamp = max(self.signing.timestamp, timestamp_now())

    def _check_signature(self, msgbuf, src_system, src_component):
        self.sync_clock()
        self._pending = verify_signature(self.signing, self._key, msgbuf, src_system, src_component)
        if self._pending is None:
            self.counters.accepted += 1
            return True
        return False

    def _allow_unsigned(self, mav, msg_id):
        # pymavlink asks this for every packet without a valid signature (also after a failed
        # check_signature, whose reason is pending).
        reason, self._pending = self._pending or "unsigned", None
        if reason == "unsigned" and msg_id in self._allowed_ids:
            self.counters.unsigned_allowed += 1
            return True
        setattr(self.counters, reason, getattr(self.counters, reason) + 1)
        return False
