"""
The tests' fixtures: a private rclpy context in a ROS domain of its own, nodes and Systems on it.

The helpers are in helpers.py. Without rclpy a test module that needs ROS 2 is not collected
(``helpers.needs_ros``, read from its imports), so such modules import it at the top like any
other module; with ``--ros-only`` only those are (what a second distribution runs).
"""

import importlib.util
import os
import time
import uuid

from helpers import command_of, deadline, leftovers, needs_ros, System
import pytest

WITHOUT_ROS = importlib.util.find_spec('rclpy') is None


def pytest_addoption(parser):
    """Add --ros-only."""
    parser.addoption('--ros-only', action='store_true',
                     help='collect only the test modules that need ROS 2 (helpers.needs_ros): '
                     'the others do not depend on the distribution')


def pytest_ignore_collect(collection_path, config):
    """Leave out the modules that need ROS 2 without rclpy, the others with --ros-only."""
    if not collection_path.match('test_*.py'):
        return None
    if WITHOUT_ROS and needs_ros(collection_path):
        return True
    if config.getoption('ros_only') and not needs_ros(collection_path):
        return True
    return None


@pytest.fixture
def ros_context():
    """Yield an initialised private rclpy Context on a domain no other run is using."""
    import rclpy
    from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env
    saved = dict(os.environ)
    with DomainLock() as domain_id:
        os.environ.update({k: v for k, v in isolated_env(domain_id).items()
                           if k.startswith('ROS_')})
        context = rclpy.Context()
        context.init(domain_id=domain_id)
        try:
            yield context
        finally:
            context.try_shutdown()
            os.environ.clear()
            os.environ.update(saved)  # a later test does not inherit this domain


@pytest.fixture
def make_node(ros_context):
    """Yield a function that builds nodes on the test's context; destroy them afterwards."""
    made = []

    def make(cls, *args, **kwargs):
        made.append(cls(*args, context=ros_context, use_global_arguments=False, **kwargs))
        return made[-1]
    yield make
    for node in made:
        node.destroy_node()


@pytest.fixture
def system_factory(ros_context):
    """Build Systems on the test's context and destroy them afterwards."""
    made = []

    def make(env_type, steps, seed=0, **options):
        made.append(System(ros_context, env_type, steps, seed, **options))
        return made[-1]
    yield make
    for system in made:
        system.close()


@pytest.fixture(autouse=True)
def no_process_outlives_its_test():
    """Fail a test that leaves a process behind, and end it, so that no later test meets it."""
    os.environ['RMLGS_TEST_ID'] = test_id = uuid.uuid4().hex  # every child started here has it
    tag = f'RMLGS_TEST_ID={test_id}'
    yield
    end = deadline(15)  # an orphan ends within ORPHAN_GRACE of its supervisor
    while leftovers(tag) and time.monotonic() < end:
        time.sleep(0.2)
    left = {pid: command_of(pid) for pid in leftovers(tag)}
    for pid in left:
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    assert not left, f'processes outlived the test (killed now): {left}'
