"""The graph as a node sees it: which names of its namespace other nodes hold."""

from __future__ import annotations

import collections
import time

from rclpy.node import Node
from rmlgs_ros.nodes.parameters import ConfigError

GRAPH_WAIT = 1.5  # seconds a node started by hand watches the graph for its name, before spinning
NEWCOMER_AGE = 6.0  # seconds: a node this young that meets its name refuses (discovery is slow)
GRAPH_CHECK_PERIOD = 0.5  # seconds between later looks for a node of the same name


def names_taken(node: Node, names=None, wait: float = GRAPH_WAIT, until=None, ours=()) -> list:
    """
    Return which of ``names`` (default: the node's own) other nodes of its namespace hold.

    Discovery takes a moment: the graph is watched for up to ``wait`` seconds (no spinning
    needed), ``until()`` called between looks (it may raise to give up). A name in ``ours``
    (nodes this process started) is taken only when it is there twice.
    """
    names = list(names or [node.get_name()])
    own, namespace = node.get_name(), node.get_namespace()
    deadline = time.monotonic() + wait
    while True:
        present = collections.Counter(n for n, ns in node.get_node_names_and_namespaces()
                                      if ns == namespace)
        taken = [n for n in names if present[n] > (n == own or n in ours)]
        if taken or time.monotonic() >= deadline:
            return taken
        if until is not None:
            until()
        time.sleep(0.05)


def refuse_duplicate(node: Node, wait: float = GRAPH_WAIT) -> None:
    """Raise ConfigError if a node of the same name runs in this domain and namespace."""
    if names_taken(node, wait=wait):
        raise ConfigError(
            f'a node named {node.get_fully_qualified_name()} is running already in ROS domain '
            f'{node.context.get_domain_id()}: stop it, or start this one in another namespace '
            '(--ros-args -r __ns:=/other) or domain (ROS_DOMAIN_ID)')
