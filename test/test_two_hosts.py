"""Two hosts: the LCS nodes in one network namespace, world, trainer and supervisor in another."""

import json
import os
import signal
import subprocess
import uuid

from helpers import BIN, core_rows, leftovers, report_rows, timeout
import pytest
from rmlgs_ros.core.roles import LCS_NAMES
from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env

ADDRESSES = ('10.213.7.1/24', '10.213.7.2/24')  # a private test network inside our namespaces
CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config', 'rmlgs.yaml')


def ip(*args, check=True):
    """Run ``ip`` and return the completed process."""
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


@pytest.fixture
def hosts():
    """Make two network namespaces joined by a veth pair; yield their names; remove them."""
    tag = uuid.uuid4().hex[:6]
    names = (f'rmlgs_lcs_{tag}', f'rmlgs_world_{tag}')
    try:
        ip('netns', 'add', names[0])
    except (OSError, subprocess.CalledProcessError) as e:
        pytest.skip(f'network namespaces are not allowed here: {e}')
    try:
        ip('netns', 'add', names[1])
        veth = (f'va{tag}', f'vb{tag}')
        ip('link', 'add', veth[0], 'type', 'veth', 'peer', 'name', veth[1])
        for ns, dev, address in zip(names, veth, ADDRESSES):
            ip('link', 'set', dev, 'netns', ns)
            ip('-n', ns, 'addr', 'add', address, 'dev', dev)
            ip('-n', ns, 'link', 'set', dev, 'up', 'multicast', 'on')
            ip('-n', ns, 'link', 'set', 'lo', 'up')
            ip('-n', ns, 'route', 'add', 'default', 'dev', dev)
        yield names
    finally:
        for ns in names:
            ip('netns', 'del', ns, check=False)


@pytest.fixture
def domain():
    """Yield a ROS domain held for the test: no other run on this machine takes it meanwhile."""
    with DomainLock() as domain_id:
        yield domain_id


def stopped(proc):
    """Wait for a terminated node to end (killed if it outlives its bound); its exit code."""
    try:
        return proc.wait(timeout=timeout(20))
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        return f'alive {timeout(20):.0f} s after SIGTERM'


def test_run_across_two_hosts_gives_the_one_host_result(hosts, domain, tmp_path):
    """The run completes over the veth link, with the same steps as on one host."""
    tag = f'RMLGS_TEST_TAG={uuid.uuid4().hex}'
    env = isolated_env(domain, localhost=False)
    env.update({'FASTDDS_BUILTIN_TRANSPORTS': 'UDPv4', tag.split('=')[0]: tag.split('=')[1]})
    namespace = f'/two_hosts_{domain}'
    reports = tmp_path / 'reports'
    logs = {name: tmp_path / f'{name}.log' for name in LCS_NAMES}
    lcs = []
    for name, log in logs.items():
        with log.open('w') as out:
            lcs.append(subprocess.Popen(
                ['ip', 'netns', 'exec', hosts[0], os.path.join(BIN, name), '--ros-args', '-r',
                 f'__node:={name}', '-r', f'__ns:={namespace}', '--params-file', CONFIG, '-p',
                 'seed:=4'], env=env, stdout=out, stderr=subprocess.STDOUT))
    try:
        proc = subprocess.run(
            ['ip', 'netns', 'exec', hosts[1], os.path.join(BIN, 'supervisor'),
             '--nodes', 'world,trainer', '--namespace', namespace, '--domain-id',
             str(domain), '--discovery', 'subnet', '--env-type', '3', '--steps', '300',
             '--seed', '4', '--report-dir', str(reports), '--progress', '0', '--no-figures'],
            env=env, capture_output=True, text=True, timeout=timeout(180))
    finally:
        for p in lcs:
            p.terminate()
        codes = {name: stopped(p) for name, p in zip(LCS_NAMES, lcs)}
    said = '\n'.join(f'{name}: {log.read_text()[-2000:]}' for name, log in logs.items())
    assert proc.returncode == 0, proc.stdout + proc.stderr + said
    # Each ended by itself: normally, or by the kernel once its files were written (base.run).
    assert all(code in (0, -signal.SIGALRM) for code in codes.values()), (codes, said)
    # The step loop really crossed the link: 300 steps are well over 100 kB each way.
    stats = ip('-n', hosts[0], '-s', '-j', 'link', 'show').stdout
    link = [i for i in json.loads(stats) if i['ifname'] != 'lo'][0]['stats64']
    assert link['rx']['bytes'] > 100_000 and link['tx']['bytes'] > 100_000, link
    assert report_rows(reports)[1] == core_rows(3, 300, 4)
    assert leftovers(tag) == []
