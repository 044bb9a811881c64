"""Child processes (pure, no rclpy): a supervised child never outlives its supervisor."""

import fcntl
import os
import subprocess
import sys
import textwrap

from helpers import wait_for
import pytest
from rmlgs_ros.lifecycle import _alive, SUPERVISOR_ENV
from rmlgs_ros.supervisor.isolation import DomainLock, TRANSPORT_CHOICES, transports_after_crash
from rmlgs_ros.supervisor.processes import Process, Respawn

# A node's life in miniature: it learns it is supervised only after its supervisor died (a slow
# start), then waits for the stop flag as a node does, or ignores the signal (a stuck main thread),
# or stops and then hangs in C code that keeps the GIL (a DDS call at shutdown: ``PyDLL`` calls
# keep it), where no thread of Python can run.
CHILD = textwrap.dedent("""
    import ctypes, signal, sys, time
    from rmlgs_ros.lifecycle import die_with_parent, StopRequest
    time.sleep(1.0)
    with StopRequest() as stop:
        if sys.argv[2] == 'stuck':
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
        die_with_parent(grace=1.0, period=0.1)
        while not stop.requested:
            time.sleep(0.05)
    if sys.argv[2] == 'hangs':
        ctypes.PyDLL(None).sleep(60)
    open(sys.argv[1], 'w').write('stopped')
""")

# The supervisor: starts the child and dies at once. Nobody reaps it while the child starts.
PARENT = textwrap.dedent("""
    import os, subprocess, sys
    child = subprocess.Popen([sys.executable, '-c', sys.argv[1], *sys.argv[2:]],
                             env={**os.environ, %r: str(os.getpid())}, start_new_session=True)
    print(child.pid, flush=True)
    os._exit(0)
""" % SUPERVISOR_ENV)


@pytest.mark.parametrize('how', ['stops', 'stuck', 'hangs'])
def test_a_child_ends_when_its_supervisor_died_unreaped_before_it_looked(tmp_path, how):
    """The supervisor is a zombie when the child starts watching: the child ends all the same."""
    flag = tmp_path / 'flag'
    parent = subprocess.Popen([sys.executable, '-c', PARENT, CHILD, str(flag), how],
                              stdout=subprocess.PIPE, text=True)
    child = int(parent.stdout.readline())
    try:
        # A zombie: dead, not reaped (it exits right after printing the child's pid).
        wait_for(lambda: not _alive(parent.pid), 10, 'the supervisor to die unreaped')
        wait_for(lambda: not _alive(child), 8, 'the orphan to end')
        assert flag.exists() == (how == 'stops')  # the handler ran, or the grace ran out
    finally:
        parent.wait()
        if _alive(child):
            os.kill(child, 9)


def test_an_inherited_domain_lock_holds_the_domain_until_the_child_ends():
    """The supervisor's lock passed to a child: the domain is not free while the child lives."""
    lock = DomainLock()
    domain = lock.acquire()
    child = subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(60)'],
                             pass_fds=(lock.fileno(),))
    try:
        lock.release()
        with open(DomainLock.path_of(domain), 'a') as f:
            with pytest.raises(OSError):
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            child.kill()
            child.wait()
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)  # free once the child has ended
    finally:
        child.kill()
        child.wait()


def test_a_respawned_process_gets_the_respawn_environment(tmp_path):
    """``Respawn.env`` is added for a respawn only: the first start has the plain environment."""
    log = tmp_path / 'child.log'
    child = Process('child', [sys.executable, '-c',
                              'import os; print(os.environ.get("RMLGS_TEST_T", "-"))'],
                    log_path=str(log), env={'PATH': os.environ.get('PATH', '')},
                    respawn=Respawn(respawn=True, delay=0.0, env={'RMLGS_TEST_T': 'UDPv4'}))
    child.start()
    events = []

    def three_events():  # died, respawned, died
        event = child.update()
        events.extend([event.what] if event else [])
        return len(events) >= 3
    wait_for(three_events, 20, 'died, respawned, died', lambda: str(events))
    assert events == ['died', 'respawned', 'died']
    assert log.read_text().split() == ['-', 'UDPv4']
    child.stop()


@pytest.mark.parametrize('lib, variable', [
    ('libfastrtps.so.2.14', 'FASTRTPS_DEFAULT_PROFILES_FILE'),  # Fast DDS 2 (Jazzy)
    ('libfastdds.so.3.2', 'FASTDDS_DEFAULT_PROFILES_FILE'),  # Fast DDS 3 (Kilted)
])
def test_a_crash_restart_talks_udp_unless_the_user_chose_the_transports(tmp_path, lib, variable):
    """A restarted node: UDP alone (Fast DDS SHM after SIGKILL); a user's choice stays."""
    maps = tmp_path / 'maps'
    maps.write_text(f'7f00-7f01 r-xp 0 08:01 1 /opt/ros/lib/{lib}\n')
    local = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    assert transports_after_crash(local, 'p.xml', str(maps)) == {
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SYSTEM_DEFAULT', variable: 'p.xml'}
    assert transports_after_crash({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'}, 'p.xml',
                                  str(maps)) == {'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4'}
    for choice in TRANSPORT_CHOICES:
        assert transports_after_crash({**local, choice: 'x'}, 'p.xml', str(maps)) == {}
    maps.write_text('7f00-7f01 r-xp 0 08:01 1 /opt/ros/lib/librmw_cyclonedds_cpp.so\n')
    assert transports_after_crash(local, 'p.xml', str(maps)) == {}  # not Fast DDS: nothing


def test_restarts_in_a_row_are_limited_and_a_long_life_starts_the_row_anew():
    """
    The delay doubles and ``max_retries`` ends restarts in a row.

    A death after ``stable`` seconds up is the first again (a long run survives rare crashes);
    every restart counts in ``retries``.
    """
    child = Process('child', [sys.executable, '-c', 'raise SystemExit(1)'],
                    respawn=Respawn(respawn=True, delay=1.0, max_retries=2, stable=60.0))
    seen = []
    for uptime in (1, 61, 1, 1):  # how long each life lasted (as the supervisor saw its death)
        if child.popen is None:
            child.start()
        else:
            assert child.update(child.respawn_at).what == 'respawned'
        child.popen.wait()
        event = child.update(child.started_at + uptime)
        seen.append((event.what, event.delay))
    assert seen == [('died', 1.0), ('died', 1.0), ('died', 2.0), ('gave up', 0.0)]
    assert child.retries == 3
