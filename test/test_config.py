"""The parameter file holds every declared parameter with its default; the nodes declare them."""

import os

import pytest
from rmlgs_ros.core.roles import ALL_LCS, FLAT, Options
from rmlgs_ros.nodes.config import CHECKS_OBSERVATIONS, declared
from rmlgs_ros.nodes.factory import make_node
import yaml

CONFIG = os.path.join(os.path.dirname(__file__), '..', 'config', 'rmlgs.yaml')
NODES = (*Options().nodes, FLAT)  # every node of either architecture


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_parameter_file_holds_every_parameter_with_its_default(name):
    """config/rmlgs.yaml sets each declared parameter of a node to its default, and no other."""
    with open(CONFIG) as f:
        config = yaml.safe_load(f)
    shared = config['/**']['ros__parameters']
    keys = dict(config[f'/**/{name}']['ros__parameters'])
    for key, value in shared.items():
        if key == 'world.emergency_distance':  # the world's, and the nodes checking by it
            applies = name in ('world', *CHECKS_OBSERVATIONS)
        elif name in ALL_LCS:
            applies = True
        else:  # the run's options; the trainer draws no random numbers: it has no seed
            applies = key.startswith('experiment.') or (key == 'seed' and name == 'world')
        if applies:
            keys[key] = value
    assert keys == {d.name: d.default for d in declared(name)}


@pytest.mark.parametrize('name', sorted(NODES))
def test_the_node_declares_the_declared_parameters(ros_context, name):
    """What ros2 param list/describe shows is rmlgs_ros.nodes.config: names, docs, read-only."""
    node = make_node(name, context=ros_context, use_global_arguments=False)
    try:
        names = set(node.get_parameters_by_prefix('')) - {'use_sim_time',
                                                          'start_type_description_service'}
        assert names == {d.name for d in declared(name)}
        for d in declared(name):
            descriptor = node.describe_parameter(d.name)
            assert (descriptor.description, descriptor.read_only) == (d.doc, d.read_only), d.name
    finally:
        node.destroy_node()
