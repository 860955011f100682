"""PROVISIONAL MAVLink 2 signing for vehicle links, until ``drake_vrb.mavlink.signing`` (the
shared module for every link: key files with permission checks, pymavlink signing with
counters) replaces it. Everything here is reached through one object with ``setup(link)``,
the hook that :func:`drake_vrb.mavlink.link.open_udp_link` calls, so switching means passing
the shared module's object instead.

What a link with a key does (MAVLink 2 message signing, pymavlink's implementation):

* every outgoing frame is signed (13 bytes: link id, a 48-bit timestamp in 10 us units since
  2015-01-01, the first 6 bytes of SHA-256(key | frame)); ``UdpLink.send`` keeps the
  timestamp strictly increasing and never behind the wall clock;
* an incoming frame is accepted only if its signature is valid, and its timestamp is newer than
  the last one of its stream (link id, system, component) -- replays are refused -- and a new
  stream is at most 60 s behind this end's clock;
* unsigned frames are refused (``allow_unsigned=False``) and every refusal is counted by reason
  in the link's :class:`~drake_vrb.mavlink.link.LinkCounters`.

pymavlink's own ``MAVLink.check_signature`` stores a stream's timestamp BEFORE it verifies the
hash, so a single forged frame with a future timestamp locks the real sender out;
:func:`install_verified_signature_check` verifies the hash first.
"""

import hashlib
import hmac
import os
import pathlib
import stat

from drake_vrb.mavlink.link import signing_timestamp

NEW_STREAM_WINDOW = 6000 * 1000  # 60 s in 10 us units (MAVLink's rule for a stream never seen)


def key_from_passphrase(passphrase):
    """32-byte key of a passphrase: SHA-256, MAVProxy's ``signing setup PASSPHRASE`` rule."""
    return hashlib.sha256(str(passphrase).encode()).digest()


def read_key_file(path):
    """The 32-byte key in ``path``: 64 hex digits, else a passphrase (SHA-256 of the stripped
    text, as MAVProxy derives it). Refused (ValueError naming the file) when group or others
    may read or write it, or when it is empty."""
    path = pathlib.Path(path)
    try:
        mode = path.stat().st_mode
        text = path.read_text().strip()
    except OSError as error:
        raise ValueError(f"signing key {path}: cannot read: {error.strerror}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(f"signing key {path}: group or others may access it (mode "
                         f"{stat.filemode(mode)}); run: chmod 600 {path}")
    if not text:
        raise ValueError(f"signing key {path}: the file is empty")
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    return key if len(key) == 32 else key_from_passphrase(text)


def install_verified_signature_check(link):
    """Replace pymavlink's signature check on ``link.mav`` by one that verifies the hash first
    and counts refusals by reason in ``link.counters``."""
    mav, counters = link.mav, link.counters

    def check_signature(msgbuf, src_system, src_component):
        signing = mav.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        mav._drake_vrb_signed_failure = True  # read by the unsigned callback below
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            counters.bad_signature += 1
            return False
        low, high = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
        timestamp = low + (high << 32)
        stream = (msgbuf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is not None and timestamp <= last:
            counters.replayed += 1
            return False
        if last is None and timestamp + NEW_STREAM_WINDOW < signing.timestamp:
            counters.stale_stream += 1
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        mav._drake_vrb_signed_failure = False
        counters.signed_accepted += 1
        return True

    mav.check_signature = check_signature


class ProvisionalSigning:
    """Signing for vehicle links (PROVISIONAL, see the module docstring): ``setup(link)`` signs
    the link's output with ``key`` (32 bytes) and refuses unsigned, wrongly signed and replayed
    input (or lets unsigned input through with ``allow_unsigned=True``, still counted).

    Use :meth:`from_key_file` for a key file with restrictive permissions.
    """

    def __init__(self, key, *, allow_unsigned=False, link_id=0):
        key = bytes(key)
        if len(key) != 32:
            raise ValueError(f"signing key: expected 32 bytes, got {len(key)}")
        self.key = key
        self.allow_unsigned = bool(allow_unsigned)
        self.link_id = int(link_id)

    @classmethod
    def from_key_file(cls, path, **kwargs):
        return cls(read_key_file(path), **kwargs)

    def setup(self, link):
        counters = link.counters

        def unsigned(mav, message_id):
            # pymavlink also asks this callback about signed frames that failed the check.
            if getattr(mav, "_drake_vrb_signed_failure", False):
                mav._drake_vrb_signed_failure = False
                return False
            if not self.allow_unsigned:
                counters.unsigned_rejected += 1
            return self.allow_unsigned

        link.setup_signing(self.key, sign_outgoing=True, allow_unsigned_callback=unsigned,
                           initial_timestamp=signing_timestamp(), link_id=self.link_id)
        install_verified_signature_check(link)


def write_key_file(path, key):
    """Write ``key`` (32 bytes) as hex to ``path`` readable by its owner only (for tests and
    for ``drake-vrb vehicles`` users who need a key)."""
    path = pathlib.Path(path)
    descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(descriptor, "w") as handle:
        handle.write(bytes(key).hex() + "\n")
    os.chmod(path, 0o600)
    return path
