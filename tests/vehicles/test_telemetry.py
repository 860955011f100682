"""Stream schedules: default rates, SET_MESSAGE_INTERVAL (microseconds, 0 = default, -1 = off),
wall-clock cadence without catching up after a stall."""

from pymavlink.dialects.v20 import ardupilotmega as mavlink

from drake_vrb.vehicles.telemetry import DEFAULT_RATES, MAX_RATE, Streams

POSITION = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


def count(streams, message_id, start, end, step=0.001):
    n, t = 0, start
    while t < end:
        n += message_id in streams.due(t)
        t += step
    return n


def test_rates_follow_set_message_interval():
    streams = Streams()
    assert count(streams, POSITION, 0.0, 1.0) == DEFAULT_RATES[POSITION]  # 10 Hz
    assert streams.set_interval(POSITION, 20000) == 50.0
    assert count(streams, POSITION, 1.0, 2.0) == 50
    assert streams.set_interval(POSITION, -1) == 0.0 and count(streams, POSITION, 2.0, 3.0) == 0
    assert streams.set_interval(POSITION, 0) == DEFAULT_RATES[POSITION]
    assert streams.set_interval(POSITION, 10) == MAX_RATE
    assert streams.set_interval(mavlink.MAVLINK_MSG_ID_SCALED_IMU, 20000) is None  # not streamable


def test_a_stall_does_not_cause_a_burst():
    streams = Streams()
    streams.set_interval(POSITION, 20000)
    count(streams, POSITION, 0.0, 1.0)
    assert POSITION in streams.due(5.0)  # after 4 s without a call: once, not 200 times
    assert POSITION not in streams.due(5.001)
