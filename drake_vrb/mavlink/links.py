"""Receiving what has arrived on a pymavlink connection, without blocking, in bounded batches,
one UDP datagram at a time.

pymavlink's parser is a byte stream: over UDP it carries the bytes left from one datagram into
the next, so a truncated or malformed datagram (noise, or anyone who can send to the port)
whose header announces a long packet swallows the start of the next genuine one.
:func:`receive_messages` parses every datagram on its own (a MAVLink packet never spans UDP
datagrams) and discards what is left of it. Malformed and truncated data comes back as
pymavlink ``BAD_DATA`` messages, to be counted.
"""

import sys

MAX_BATCH = 1000  # messages per call: a flood costs a bounded time per poll, the kernel drops the rest


def _reset_parser(mav):
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = sys.modules[type(mav).__module__].HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


def receive_messages(connection, limit=MAX_BATCH):
    """The messages (at most ``limit``) that have arrived on ``connection`` (a
    ``mavutil.mavfile``), without waiting: per datagram for UDP, else as pymavlink parses the
    stream. A socket error ends the batch."""
    messages = []
    udp = hasattr(connection, "udp_server")  # pymavlink's mavudp
    while len(messages) < limit:
        try:
            if not udp:
                message = connection.recv_msg()
                if message is None:
                    break
                messages.append(message)
                continue
            data = connection.recv()
        except OSError:
            break
        if not data:
            break
        mav = connection.mav
        _reset_parser(mav)
        batch = mav.parse_buffer(data) or []
        if mav.buf_len() > 0:  # the datagram ended inside a packet
            leftover = bytes(mav.buf[mav.buf_index:])
            batch.append(sys.modules[type(mav).__module__].MAVLink_bad_data(leftover, "truncated datagram"))
        _reset_parser(mav)
        for message in batch:
            connection.post_message(message)
        messages.extend(batch)
    return messages
