"""
Child processes: start them, respawn them when they die, stop them.

A :class:`Process` owns one child's whole life (as ros2/launch's ``ExecuteLocal``): its command,
its log, its :class:`Respawn` policy and its counts. Stopping escalates SIGINT -> SIGTERM ->
SIGKILL to the child's process group. It imports no rclpy (the benchmarks use it too).
"""

import contextlib
import dataclasses
import os
import signal
import subprocess
import time
from typing import Dict, Iterable, List, Optional

from rmlgs_ros.lifecycle import SUPERVISOR_ENV


@dataclasses.dataclass(frozen=True)
class StopTimeouts:
    """Seconds to wait after each signal of a stop before the next one."""

    sigint: float = 5.0   # after SIGINT, before SIGTERM (a node saves its rule store)
    sigterm: float = 3.0  # after SIGTERM, before SIGKILL
    sigkill: float = 5.0  # after SIGKILL, for the process to be reaped


@dataclasses.dataclass(frozen=True)
class Respawn:
    """What to do when a process dies: respawn it after a delay doubled each time, or not."""

    respawn: bool = False
    delay: float = 0.5        # seconds before the first respawn
    max_delay: float = 8.0    # the delay doubles with each respawn in a row up to this
    max_retries: int = 5      # respawns in a row before giving up
    stable: float = 60.0      # seconds up after which a death starts the row anew
    fatal: tuple = ()         # exit statuses that are not respawned (a respawn would fail too)
    env: Dict[str, str] = dataclasses.field(default_factory=dict)  # added for a respawn


@dataclasses.dataclass
class Event:
    """Something that happened to a process: ``died``, ``respawned`` or ``gave up``."""

    what: str
    code: Optional[int] = None
    delay: float = 0.0


class Process:
    """One child process, in a process group of its own, with its respawn policy and counts."""

    def __init__(self, name: str, argv: List[str], env: Optional[dict] = None,
                 log_path: Optional[str] = None, respawn: Respawn = Respawn(),
                 supervised: bool = True, pass_fds: Iterable[int] = ()):
        self.name, self.argv, self.log_path, self.respawn = name, list(argv), log_path, respawn
        self.pass_fds = tuple(pass_fds)  # inherited by the child (the run's domain lock)
        self.env = dict(os.environ if env is None else env)
        if supervised:
            self.env[SUPERVISOR_ENV] = str(os.getpid())
        self.popen: Optional[subprocess.Popen] = None
        self.retries = self.streak = 0  # respawns so far; in a row (``stable``)
        self.started_at, self.respawn_at = 0.0, None  # when it last started; the next is due
        self.gave_up = False

    def start(self) -> None:
        """Start (or start again) the process; its output goes to its log (appended)."""
        out = open(self.log_path, 'ab') if self.log_path else subprocess.DEVNULL
        self.started_at = time.monotonic()
        try:
            self.popen = subprocess.Popen(self.argv, env=self.env, stdin=subprocess.DEVNULL,
                                          stdout=out, stderr=subprocess.STDOUT,
                                          start_new_session=True, pass_fds=self.pass_fds)
        finally:
            if self.log_path:
                out.close()

    @property
    def returncode(self) -> Optional[int]:
        """Return the exit status, or None while it runs (or before it started)."""
        return None if self.popen is None else self.popen.poll()

    def update(self, now: Optional[float] = None) -> Optional[Event]:
        """Watch the process: note its death, respawn it when due; return the ``Event``, if any."""
        now = time.monotonic() if now is None else now
        if self.respawn_at is not None:
            if now < self.respawn_at:
                return None
            self.respawn_at = None
            self.retries, self.streak = self.retries + 1, self.streak + 1
            self.env.update(self.respawn.env)
            self.start()
            return Event('respawned')
        code = self.returncode
        if self.popen is None or code is None or self.gave_up:
            return None
        if now - self.started_at >= self.respawn.stable:
            self.streak = 0
        if not self.respawn.respawn or self.streak >= self.respawn.max_retries \
                or code in self.respawn.fatal:
            self.gave_up = True
            return Event('gave up', code)
        delay = min(self.respawn.delay * 2 ** self.streak, self.respawn.max_delay)
        self.respawn_at = now + delay
        return Event('died', code, delay)

    def last_line(self) -> str:
        """Return the last line of its log ('' if none)."""
        try:
            with open(self.log_path, 'rb') as f:
                f.seek(max(0, os.path.getsize(self.log_path) - 4096))
                lines = f.read().decode(errors='replace').strip().splitlines()
        except (OSError, TypeError):
            return ''
        return lines[-1] if lines else ''

    def stop(self, timeouts: StopTimeouts = StopTimeouts()) -> Optional[str]:
        """Stop it: SIGINT, SIGTERM, SIGKILL; return the last signal sent (None: it ended)."""
        return stop_all([self], timeouts).get(self.name)


def stop_all(processes: Iterable[Process], timeouts: StopTimeouts = StopTimeouts()) -> dict:
    """
    Stop processes: SIGINT, then SIGTERM, then SIGKILL; return the last signal each was sent.

    Each signal goes to every process group at once, then the wait; ended ones are not listed.
    """
    procs = {}
    for p in processes:
        p.respawn_at = None
        if p.popen is not None:
            procs[p.name] = p.popen
    how = {}
    for sig, wait in ((signal.SIGINT, timeouts.sigint), (signal.SIGTERM, timeouts.sigterm),
                      (signal.SIGKILL, timeouts.sigkill)):
        running = [n for n, p in procs.items() if p.poll() is None]
        for name in running:
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(procs[name].pid, sig)
            how[name] = sig.name
        deadline = time.monotonic() + wait
        for name in running:
            with contextlib.suppress(subprocess.TimeoutExpired):
                procs[name].wait(max(0.0, deadline - time.monotonic()))
    return how
