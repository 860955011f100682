"""Stop signals: the first asks the run to stop, a second quits, handlers are restored, signals
ignored by the parent (nohup) stay ignored, and outside a run they end the program cleanly."""

import os
import signal
import threading

import pytest

from drake_vrb.monitoring import interrupts
from drake_vrb.monitoring.interrupts import RunInterrupted, StopOnSignals, interrupted_exit_code


@pytest.fixture
def no_detach(monkeypatch):
    monkeypatch.setattr(interrupts, "detach_from_terminal", lambda: None)  # keep pytest's console


@pytest.mark.parametrize("signum", interrupts.STOP_SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_the_first_signal_requests_a_stop_and_the_second_quits(signum, no_detach):
    before = signal.getsignal(signum)
    with StopOnSignals() as stop:
        assert not stop.requested and stop.exit_code is None
        os.kill(os.getpid(), signum)
        assert stop.requested and stop.signum == signum and stop.exit_code == 128 + signum
        with pytest.raises(RunInterrupted) as raised:
            os.kill(os.getpid(), signum)
        assert raised.value.exit_code == 128 + signum and isinstance(raised.value, KeyboardInterrupt)
    assert signal.getsignal(signum) is before


def test_a_signal_the_parent_ignores_stays_ignored(no_detach):
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)  # what nohup does
    try:
        with StopOnSignals() as stop:
            os.kill(os.getpid(), signal.SIGHUP)
            assert not stop.requested
        assert signal.getsignal(signal.SIGHUP) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGHUP, previous)


def test_outside_the_main_thread_nothing_is_installed():
    seen = {}

    def run():
        with StopOnSignals() as stop:
            seen["requested"] = stop.requested
            seen["handler"] = signal.getsignal(signal.SIGTERM)

    before = signal.getsignal(signal.SIGTERM)
    thread = threading.Thread(target=run)
    thread.start()
    thread.join()
    assert seen == {"requested": False, "handler": before}


def test_outside_a_run_sigterm_raises_like_ctrl_c():
    before = signal.getsignal(signal.SIGTERM)
    with interrupts.raise_on_stop_signals():
        with pytest.raises(RunInterrupted) as raised:
            os.kill(os.getpid(), signal.SIGTERM)
    assert raised.value.signum == signal.SIGTERM and raised.value.exit_code == 143
    assert signal.getsignal(signal.SIGTERM) is before
    assert interrupted_exit_code(signal.SIGINT) == 130 and interrupted_exit_code(signal.SIGHUP) == 129
