"""Shared fixtures: a private rclpy context in a ROS domain of its own; a spin helper."""

import math
import os
import sys
import time

import pytest

BIN = os.path.dirname(sys.executable)  # the venv's console scripts: the installed executables


@pytest.fixture
def ros_context():
    """Yield an initialised private rclpy Context on a domain no other run is using."""
    rclpy = pytest.importorskip('rclpy')
    from rmlgs_ros.isolation import DomainLock, isolated_env
    with DomainLock() as domain_id:
        os.environ.update({k: v for k, v in isolated_env(domain_id).items()
                           if k.startswith('ROS_')})
        context = rclpy.Context()
        context.init(domain_id=domain_id)
        try:
            yield context
        finally:
            context.try_shutdown()


def spin_until(executor, done, timeout):
    """Spin ``executor`` until ``done()`` is true or ``timeout`` seconds pass; return it."""
    deadline = time.monotonic() + timeout
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    return done()


def matches(condition, message):
    """Whether a ternary condition matches a message (written out, independent of the code)."""
    return all(c == '#' or c == m for c, m in zip(condition, message))


def best_rule(cs, message):
    """Return the matching rule with the highest deterministic bid (first on a tie), or None."""
    p = cs.params
    best, best_bid = None, -math.inf
    for rule in cs.rules():
        if matches(rule.condition, message):
            bid = p.c_bid * (p.bid1 + p.bid2 * rule.specificity) * rule.strength
            if bid > best_bid:
                best, best_bid = rule, bid
    return best
