"""MAVLink 2 signing of the vehicle links (:func:`drake_vrb.mavlink.link.open_udp_link`): one
object with ``setup(link)``, the hook that ``open_udp_link`` calls. The key files and the
signature check are those of :mod:`drake_vrb.mavlink.signing`; here they count into the link's
:class:`~drake_vrb.mavlink.link.LinkCounters`.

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
:func:`install_verified_signature_check` verifies the hash first
(:func:`drake_vrb.mavlink.signing.verify_signature`).
"""

import hashlib
import os
import pathlib

from drake_vrb.mavlink.link import signing_timestamp
from drake_vrb.mavlink.signing import SigningKeyError, load_signing_key, verify_signature


def key_from_passphrase(passphrase):
    """32-byte key of a passphrase: SHA-256, MAVProxy's ``signing setup PASSPHRASE`` rule."""
    return hashlib.sha256(str(passphrase).encode()).digest()


def read_key_file(path):
    """The 32-byte key in ``path``: what :func:`drake_vrb.mavlink.signing.load_signing_key`
    reads (64 hex digits, 32 raw bytes, PX4's key file; refused when group or others may
    access it), else a passphrase (SHA-256 of the stripped text, as MAVProxy derives it).
    ValueError naming the file."""
    try:
        return load_signing_key(path)
    except SigningKeyError as error:
        if "expected 64 hexadecimal digits" not in str(error):
            raise
    text = pathlib.Path(path).read_text().strip()
    if not text:
        raise ValueError(f"signing key {path}: the file is empty")
    return key_from_passphrase(text)


def install_verified_signature_check(link):
    """Replace pymavlink's signature check on ``link.mav`` by the verify-first one, counting
    refusals by reason in ``link.counters``."""
    mav, counters = link.mav, link.counters

    def check_signature(msgbuf, src_system, src_component):
        reason = verify_signature(mav.signing, mav.signing.secret_key, msgbuf, src_system, src_component)
        mav._drake_vrb_signed_failure = reason is not None  # read by the unsigned callback
        if reason is None:
            counters.signed_accepted += 1
            return True
        setattr(counters, reason, getattr(counters, reason) + 1)
        return False

    mav.check_signature = check_signature


class LinkSigning:
    """Signing for vehicle links (module docstring): ``setup(link)`` signs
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
