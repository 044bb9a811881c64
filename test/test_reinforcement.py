"""
Tests of the reinforcement program and the performance measure (rmlgs_ros.core.reinforcement).

The verdicts and the proportions are worked out by hand (the paper's section 5:
``P = correct responses / all responses``, from the start and per block of 50).
"""

import math

import pytest
from rmlgs_ros.core.reinforcement import (MEASURES, move_correct, Performance,
                                          ReinforcementProgram, switch_correct, TrainerConfig)

# A direction, the action flags of its move, and flags that sense the same move (opposites cancel).
DIRECTIONS = {
    '1000': ('1000', '1101'), '1100': ('1100',), '0100': ('0100', '1110'),
    '0110': ('0110',), '0010': ('0010', '0111'), '0011': ('0011',), '0001': ('0001', '1011'),
    '1001': ('1001',),
}


@pytest.mark.parametrize('observation, decision, ok', [
    ('10110', '1', True), ('10110', '0', False), ('00110', '0', True), ('00110', '1', False),
    ('11000', '1', True), ('01000', '1', False), ('00000', '0', True), ('10000', '0', False),
])
def test_switch_correct(observation, decision, ok):
    """LCS-C is right exactly when it picks LCS-2 ('1') under emergency and LCS-1 ('0') else."""
    assert switch_correct(observation, decision) is ok


def test_move_correct_examples():
    """The brief's examples: '1000' with '1000' and '1101' is right, with '1010' wrong."""
    assert move_correct('1000', '1000')
    assert move_correct('1000', '1101')       # east and west cancel: north
    assert not move_correct('1000', '1010')   # north and south cancel: no move
    assert not move_correct('1000', '1100')   # north-east is not north
    assert not move_correct('1100', '1000')
    assert not move_correct('1100', '0000')


@pytest.mark.parametrize('direction', sorted(DIRECTIONS))
def test_move_correct_for_every_direction(direction):
    """Exactly the actions whose move is the direction's move are correct."""
    right = set(DIRECTIONS[direction])
    for bits in range(16):
        action = format(bits, '04b')
        assert move_correct(direction, action) is (action in right), action


def test_performance_block_and_cumulative():
    """The cumulative measure counts from the start; last_block is set as each block completes."""
    p = Performance()
    assert p.cumulative is None and p.last_block is None
    for i in range(50):
        p.add(i >= 10)                 # 10 wrong, 40 right
        if i < 49:
            assert p.last_block is None
    assert p.last_block == 40 / 50 == 0.8
    assert p.cumulative == 0.8
    for i in range(25):
        p.add(True)
    assert p.last_block == 0.8          # the block in progress does not count yet
    assert p.cumulative == 65 / 75
    for i in range(25):
        p.add(i % 5 != 0)              # 5 wrong in the second half of block 2
    assert p.last_block == 45 / 50
    assert p.cumulative == 85 / 100
    for _ in range(50):
        p.add(True)
    assert p.last_block == 1.0 and p.cumulative == 135 / 150
    assert p.as_dict() == {'responses': 150, 'correct': 135, 'cumulative': 0.9,
                           'last_block': 1.0}


def test_performance_small_block():
    """A block of 4: exact proportions after every response."""
    p = Performance(block=4)
    expected = [(1.0, None), (0.5, None), (2 / 3, None), (3 / 4, 3 / 4),
                (3 / 5, 3 / 4), (3 / 6, 3 / 4), (4 / 7, 3 / 4), (5 / 8, 2 / 4)]
    for ok, (cumulative, last) in zip([1, 0, 1, 1, 0, 0, 1, 1], expected):
        p.add(ok)
        assert p.cumulative == pytest.approx(cumulative, rel=1e-15)
        assert p.last_block == last
    assert p.total == 8 and p.correct == 5


def test_reinforcement_for_right_and_wrong():
    """Right earns the reward, wrong the punishment."""
    program = ReinforcementProgram(TrainerConfig(reward=3.0, punishment=-20.0))
    assert program.reward_for(True) == 3.0
    assert program.reward_for(False) == -20.0
    program = ReinforcementProgram(TrainerConfig(reward=1.5, punishment=-0.25, block=10))
    assert program.reward_for(True) == 1.5 and program.reward_for(False) == -0.25


def test_score_counts_each_lcs_and_the_system():
    """score() counts LCS-C, the LCS that moved, and the system (right only when both were)."""
    program = ReinforcementProgram(TrainerConfig(block=4))
    assert tuple(program.performance) == MEASURES
    steps = [(True, 'lcs_1', True), (True, 'lcs_2', False), (False, 'lcs_1', True),
             (True, 'lcs_1', True), (True, 'lcs_2', True), (False, 'lcs_2', False)]
    for step in steps:
        program.score(*step)
    perf = program.performance
    assert (perf['lcs_c'].total, perf['lcs_c'].correct) == (6, 4)
    assert (perf['lcs_1'].total, perf['lcs_1'].correct) == (3, 3)
    assert (perf['lcs_2'].total, perf['lcs_2'].correct) == (3, 1)
    assert (perf['system'].total, perf['system'].correct) == (6, 3)
    assert perf['lcs_c'].last_block == 3 / 4 and perf['system'].last_block == 2 / 4
    assert perf['lcs_1'].last_block is None and perf['lcs_2'].last_block is None
    assert perf['system'].cumulative == 0.5


def test_catch_rate_and_summary():
    """catch_rate is caught / ended episodes; summary() holds every measure."""
    program = ReinforcementProgram()
    assert program.catch_rate is None
    for outcome in ('caught', 'goal', 'caught', 'caught'):
        program.episode_end(outcome)
    assert program.episodes == 4 and program.caught == 3 and program.catch_rate == 0.75
    program.score(True, 'lcs_2', True)
    summary = program.summary()
    assert summary['episodes'] == 4 and summary['caught'] == 3 and summary['catch_rate'] == 0.75
    assert set(summary['performance']) == set(MEASURES)
    assert summary['performance']['lcs_2'] == {'responses': 1, 'correct': 1, 'cumulative': 1.0,
                                               'last_block': None}
    assert summary['performance']['lcs_1']['responses'] == 0


@pytest.mark.parametrize('name, values', [
    ('reward', {'reward': 0.0}), ('reward', {'reward': -1.0}), ('reward', {'reward': math.inf}),
    ('reward', {'reward': math.nan}), ('punishment', {'punishment': 0.0}),
    ('punishment', {'punishment': 2.0}), ('punishment', {'punishment': -math.inf}),
    ('block', {'block': 0}), ('block', {'block': 2.5}),
])
def test_trainer_config_names_the_bad_parameter(name, values):
    """An invalid trainer parameter raises ValueError naming it."""
    with pytest.raises(ValueError, match=rf'parameter {name}\b'):
        TrainerConfig(**values)


@pytest.mark.parametrize('name, values', [
    ('reward', {'reward': '3'}), ('punishment', {'punishment': None}),
    ('block', {'block': True}),
])
def test_trainer_config_rejects_wrong_types_with_value_error(name, values):
    """A wrong type (a string from a config file, None, a bool) is a ValueError naming it too."""
    with pytest.raises(ValueError, match=rf'parameter {name}\b'):
        TrainerConfig(**values)
