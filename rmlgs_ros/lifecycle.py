"""
What every process of a run shares: stop requests, exit codes, the watch on the supervisor.

A supervised child finds the supervisor's pid in ``RMLGS_SUPERVISOR_PID``; :func:`die_with_parent`
makes sure that no node outlives its supervisor, even one that was SIGKILLed.
"""

import contextlib
import ctypes
import os
import signal
import sys
import threading
import time
from typing import Optional

SUPERVISOR_ENV = 'RMLGS_SUPERVISOR_PID'
EXIT_CONFIG, EXIT_IO = 2, 74  # a node's exit status: a bad parameter; a file it cannot write
PR_SET_PDEATHSIG = 1  # linux/prctl.h
ORPHAN_GRACE = 10.0  # seconds an orphaned node has to stop by itself before it is ended


class StopRequest:
    """
    SIGINT and SIGTERM set a flag instead of raising where the program happens to be.

    ``with StopRequest() as stop: while not stop.requested: ...``: a running callback finishes and
    the loop ends between two spins. Outside the main thread it does nothing.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.signum: Optional[int] = None
        self._previous = {}

    @property
    def requested(self) -> bool:
        """Whether a stop signal came."""
        return self.signum is not None

    def _on_signal(self, signum, frame) -> None:
        self.signum = signum

    def __enter__(self) -> 'StopRequest':
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._on_signal)
        return self

    def __exit__(self, *exc) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


def die_with_parent(sig: int = signal.SIGTERM, grace: float = ORPHAN_GRACE,
                    period: float = 0.5) -> bool:
    """
    In a supervised child: receive ``sig`` when the supervisor dies; return whether supervised.

    The kernel sends ``sig`` when the parent dies (``PR_SET_PDEATHSIG``), and a daemon thread
    sends it when it sees the supervisor gone (also one that died before the ``prctl``, or a
    zombie); the kernel ends the process ``grace`` seconds later if its handler did not.
    """
    try:
        pid = int(os.environ[SUPERVISOR_ENV])
    except (KeyError, ValueError):
        return False
    if sys.platform.startswith('linux'):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig), 0, 0, 0)
    threading.Thread(target=_watch_parent, args=(pid, sig, grace, period), daemon=True,
                     name='die_with_parent').start()
    return True


def end_within(seconds: float) -> None:
    """
    Make the kernel end this process ``seconds`` from now unless it has ended (SIGALRM).

    SIGALRM's default action runs no Python, so it holds also when the main thread is stuck in C
    code that keeps the GIL.
    """
    signal.setitimer(signal.ITIMER_REAL, seconds)


def _watch_parent(pid: int, sig: int, grace: float, period: float) -> None:
    while _alive(pid):
        time.sleep(period)
    end_within(grace)  # before the signal: its handler may lead the main thread into a hang
    os.kill(os.getpid(), sig)


def _alive(pid: int) -> bool:
    """Whether process ``pid`` runs (a zombie, dead but not reaped, does not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        with open(f'/proc/{pid}/stat') as f:
            state = f.read().rsplit(')', 1)[1].split()[0]
    except (OSError, IndexError):
        return True  # no /proc: as far as can be seen, it runs
    return state not in ('Z', 'X')
