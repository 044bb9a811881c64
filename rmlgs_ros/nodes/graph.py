"""The graph as a node sees it: which names of its namespace other nodes hold."""

from __future__ import annotations

import collections
import time

from rclpy.node import Node
from rmlgs_ros.nodes.parameters import ConfigError

GRAPH_WAIT = 1.5  # seconds a node started by hand watches the graph for its name, before spinning
NEWCOMER_AGE = 6.0  # seconds: a node this young that meets its name refuses (discovery is slow)
GRAPH_CHECK_PERIOD = 0.5  # seconds between later looks for a node of the same name


def names_in_namespace(node: Node) -> collections.Counter:
    """Return the names of the nodes in ``node``'s namespace, each with how many hold it."""
    namespace = node.get_namespace()
    return collections.Counter(n for n, ns in node.get_node_names_and_namespaces()
                               if ns == namespace)


def names_taken(node: Node, names=None, wait: float = GRAPH_WAIT, until=None, ours=()) -> list:
    """
    Return which of ``names`` (default: the node's own) other nodes of its namespace hold.

    Discovery takes a moment: the graph is watched for up to ``wait`` seconds (no spinning
    needed), ``until()`` called between looks (it may raise to give up). A name in ``ours``
    (nodes this process started) is taken only when it is there twice.
    """
    names = list(names or [node.get_name()])
    own = node.get_name()
    deadline = time.monotonic() + wait
    while True:
        present = names_in_namespace(node)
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
