"""Stopping a run cleanly on SIGINT, SIGTERM and SIGHUP, and the exit codes of the commands.

Ctrl-C (SIGINT), ``kill``/``timeout``/``docker stop``/a cancelled CI job (SIGTERM) and a closed
SSH session or terminal (SIGHUP) all mean "stop now, keep what you have". Inside
:class:`StopOnSignals` the first of them only records a stop request; the run loop (e.g.
``simulation.run_simulation``, through a Drake simulator monitor) stops at its next step and
writes its outputs. A second signal raises :class:`RunInterrupted` at once (quit without
waiting for the rest of the outputs; files are written atomically, so none is left half
written). Outside any run, :func:`raise_on_stop_signals` turns SIGTERM and SIGHUP into
:class:`RunInterrupted` like Ctrl-C's KeyboardInterrupt, so that the command line can end
with a message and the right exit code instead of a traceback (or a silent kill).

Exit codes (:data:`EXIT_OK`, ...): 0 success, 1 a run that failed (diverged, lost track, an
output that could not be written, ...), 2 bad input (arguments, scenario, a run that would not
fit in memory), 128 + the signal number when interrupted (130 SIGINT, 143 SIGTERM, 129 SIGHUP;
the outputs of the time flown so far are kept).

This module imports nothing heavy, so the command line can install the handlers first.
"""

import contextlib
import logging
import os
import signal
import sys
import threading

logger = logging.getLogger("drake_vrb")

EXIT_OK, EXIT_FAILED, EXIT_BAD_INPUT = 0, 1, 2
STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))


def signal_name(signum):
    """``"SIGTERM"`` for 15, ..."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f"signal {signum}"


def interrupted_exit_code(signum):
    """The shell's convention for a process ended by ``signum``: 128 + signum."""
    return 128 + int(signum)


class RunInterrupted(KeyboardInterrupt):
    """A stop signal that the program could not wait for (during start-up, or a second one
    during a run). A KeyboardInterrupt, so code that cleans up on Ctrl-C cleans up on it too."""

    def __init__(self, signum):
        super().__init__(signal_name(signum))
        self.signum = int(signum)

    @property
    def exit_code(self):
        return interrupted_exit_code(self.signum)


def _in_main_thread():
    return threading.current_thread() is threading.main_thread()


def _raise(signum, frame):
    raise RunInterrupted(signum)


@contextlib.contextmanager
def raise_on_stop_signals():
    """Outside a run: SIGTERM and SIGHUP raise RunInterrupted while active (SIGINT already
    raises KeyboardInterrupt); the previous handlers come back afterwards. Signals ignored by
    the parent (``nohup``) stay ignored."""
    previous = {}
    if _in_main_thread():
        for signum in STOP_SIGNALS:
            handler = signal.getsignal(signum)
            if signum != signal.SIGINT and handler is not signal.SIG_IGN:
                previous[signum] = handler
                signal.signal(signum, _raise)
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler if handler is not None else signal.SIG_DFL)


def detach_from_terminal():
    """Send further console output (Python's and C++'s) to /dev/null: after SIGHUP the
    terminal is gone, and writing to it would fail (EIO) before the outputs are written."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    for fd in (1, 2):
        try:
            os.dup2(devnull, fd)
        except OSError:
            pass
    os.close(devnull)
    sink = open(os.devnull, "w")  # lives as long as the process
    sys.stdout = sys.stderr = sink


class StopOnSignals:
    """While active, the first SIGINT, SIGTERM or SIGHUP sets :attr:`signum` (a stop request)
    instead of ending the process; a second one raises :class:`RunInterrupted`.

    ::

        with StopOnSignals() as stop:
            simulator.set_monitor(lambda context: ... if stop.requested else ...)
            ...                         # the loop ends at the next step after a signal
        code = stop.exit_code           # None if no signal arrived

    After SIGHUP the console is detached (:func:`detach_from_terminal`). Signals the parent
    set to be ignored (``nohup``) stay ignored. Outside the main thread, where Python cannot
    install signal handlers, it does nothing (``requested`` stays False). ``announce``: log that
    the run stops. Also for code that must not be interrupted half-way, such as importing
    pydrake (pybind11 turns an exception raised while a module initializes into ImportError).
    """

    def __init__(self, what="the run", announce=True):
        self.what, self.announce = what, announce
        self.signum = None
        self._previous = {}

    @property
    def requested(self):
        return self.signum is not None

    @property
    def exit_code(self):
        return None if self.signum is None else interrupted_exit_code(self.signum)

    def _handle(self, signum, frame):
        if self.signum is not None:
            raise RunInterrupted(signum)
        self.signum = signum
        if signum == getattr(signal, "SIGHUP", None):
            detach_from_terminal()
        elif self.announce:
            logger.warning("%s: stopping %s at the next step and writing its outputs (again to quit "
                           "without waiting)", signal_name(signum), self.what)

    def __enter__(self):
        if _in_main_thread():
            for signum in STOP_SIGNALS:
                previous = signal.getsignal(signum)
                if previous is not signal.SIG_IGN:
                    self._previous[signum] = previous
                    signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc_info):
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous = {}
        return False
