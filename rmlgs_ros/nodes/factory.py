"""The nodes of a run by name: what the supervisor's ``--in-process`` and the tests build."""

from rmlgs_ros.core.roles import FLAT
from rmlgs_ros.nodes.flat_node import FlatNode
from rmlgs_ros.nodes.mover_node import MoverNode
from rmlgs_ros.nodes.router_node import RouterNode
from rmlgs_ros.nodes.trainer_node import TrainerNode
from rmlgs_ros.nodes.world_node import WorldNode


def make_node(name: str, **kwargs):
    """Return the node ``name`` of a run (world, trainer or an LCS), built with ``kwargs``."""
    if name == 'world':
        return WorldNode(**kwargs)
    if name == 'trainer':
        return TrainerNode(**kwargs)
    if name == 'lcs_c':
        return RouterNode(**kwargs)
    if name == FLAT:
        return FlatNode(**kwargs)
    return MoverNode(name, **kwargs)
