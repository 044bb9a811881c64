"""The parameters, declared once: the table in docs/parameters.md and the value checks agree."""

import dataclasses
import math
import os

import pytest
from rmlgs_ros.core.classifier import Params
from rmlgs_ros.core.reinforcement import TrainerConfig
from rmlgs_ros.core.roles import FLAT, Options
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.nodes import config as params
from rmlgs_ros.nodes.config import build, declared, groups, table

ROOT = os.path.join(os.path.dirname(__file__), '..')
NODES = (*Options().nodes, FLAT)  # every node of either architecture


def docs_table():
    """Return the parameter table of docs/parameters.md, as it is written there."""
    with open(os.path.join(ROOT, 'docs', 'parameters.md')) as f:
        text = f.read()
    start = text.index('| node | parameter |')
    return text[start:text.index('\n\n', start) + 1]


def test_the_docs_table_is_the_declared_parameters():
    """docs/parameters.md shows each declared parameter (``python -m rmlgs_ros.nodes.config``)."""
    assert docs_table() == table()


@pytest.mark.parametrize('cls', [Params, WorldConfig, TrainerConfig, params.LcsParams,
                                 params.LcsCheckpoint, params.JournalCheckpoint,
                                 params.WorldParams, params.TrainerParams, Options])
def test_every_field_has_a_description(cls):
    """A parameter without a description would show an empty line in ros2 param describe."""
    for f in dataclasses.fields(cls):
        assert f.metadata.get('doc'), f'{cls.__name__}.{f.name}'


@pytest.mark.parametrize('node, name, value', [
    ('lcs_1', 'condition_bits', 0), ('lcs_c', 'condition_bits', 70), ('lcs_1', 'action_bits', -1),
    ('lcs_1', 'action_bits', 3), ('lcs_2', 'cells', -2), ('lcs_2', 'cells', 3),
    ('lcs_1', 'max_abs_reward', -1.0), ('lcs_1', 'max_abs_reward', math.nan),
    ('lcs_1', 'max_abs_reward', math.inf), ('lcs_1', 'checkpoint.period', -1),
    ('lcs_1', 'seed', -1), ('lcs_1', 'lcs.c_bid', math.nan),
    ('world', 'seed', -1), ('world', 'recorders', -3), ('world', 'steps', -1),
    ('world', 'resend_timeout', math.nan), ('world', 'resend_timeout', 0.0),
    ('world', 'world.robot_starts', [1, 2, 3]), ('world', 'world.robot_starts', [0, 0, 10, 10]),
    ('world', 'world.light_move_probability', math.nan), ('world', 'world.goal', [1]),
    ('trainer', 'trainer.reward', -3.0), ('trainer', 'trainer.punishment', 5.0),
    ('trainer', 'trainer.reward', math.nan), ('trainer', 'performance_period', 0),
    ('trainer', 'checkpoint.path', '/proc/none/trainer.jsonl'),
    ('world', 'experiment.architecture', 'tree'), ('trainer', 'experiment.credit', 'later'),
    ('lcs_1', 'experiment.pretrain_steps', 0), ('lcs_c', 'experiment.population_period', -1)])
def test_every_bad_value_is_refused_naming_its_parameter(node, name, value):
    """Building a node's groups with one bad value raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=f'parameter {name}\\b'):
        build(groups(node), {name: value})


def test_a_checkpoint_path_under_a_file_is_refused(tmp_path):
    """A checkpoint that could not be written is refused when it is set, with the reason."""
    (tmp_path / 'file').write_text('')
    ok = build(groups('lcs_1'), {'checkpoint.path': str(tmp_path / 'new' / 'dir' / 'a.json')})
    assert ok['checkpoint'].path.endswith('a.json')
    assert not (tmp_path / 'new').exists()  # checking makes nothing
    with pytest.raises(ValueError, match='checkpoint.path.*not a directory'):
        build(groups('lcs_1'), {'checkpoint.path': str(tmp_path / 'file' / 'a.json')})
    with pytest.raises(ValueError, match='checkpoint.path.*is a directory'):
        build(groups('world'), {'checkpoint.path': str(tmp_path)})


def test_good_values_are_built():
    """The defaults build; a batch of good values is taken as given."""
    for node in NODES:
        build(groups(node), {d.name: d.default for d in declared(node)})
    built = build(groups('world'), {'world.robot_starts': [1, 2, 3, 4, 5, 6], 'seed': 7})
    assert built['world'].robot_starts == ((1, 2), (3, 4), (5, 6)) and built[''].seed == 7
