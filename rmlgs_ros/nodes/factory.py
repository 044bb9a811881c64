"""The nodes of a run by name: what the supervisor's ``--in-process`` and the tests build."""

from rmlgs_ros.nodes.lcs_node import LcsNode
from rmlgs_ros.nodes.trainer_node import TrainerNode
from rmlgs_ros.nodes.world_node import WorldNode


def make_node(name: str, **kwargs):
    """Return the node ``name`` of a run (world, trainer or an LCS), built with ``kwargs``."""
    if name == 'world':
        return WorldNode(**kwargs)
    if name == 'trainer':
        return TrainerNode(**kwargs)
    return LcsNode(name, **kwargs)
