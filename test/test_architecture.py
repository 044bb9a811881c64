"""
The instruments of the paper's claims in the pure core (rmlgs_ros.core.experiment.Experiment).

The flat architecture's encoding and judgement, the modular schedule (frozen stores do not
change), the bucket brigade's payments (exact numbers on hand-built stores) and the population
samples.
"""

import math

import pytest
from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.experiment import Experiment, population_row, Responder
from rmlgs_ros.core.record import check_record
from rmlgs_ros.core.reinforcement import flat_correct, FLAT_MEASURES, move_correct
from rmlgs_ros.core.roles import (check_options, FLAT, LCS_NAMES, move_and_cells, MOVERS, Options,
                                  route, stream_seed)
from rmlgs_ros.core.world import World, WorldConfig

# Hand-built stores: no noise, no taxes, no GA, no covering, no removal.
# One rule per store, the arithmetic by hand: the removal of a punished general rule off.
EXACT = Params(initial_size=0, sigma_bid=0.0, tax_life=0.0, tax_bid=0.0, ga_period=0,
               covering=False, strength_floor=-1e9, c_bid=0.1, bid1=1.0, bid2=0.0,
               remove_punished_general=False)


# --- the flat architecture -----------------------------------------------------------------------

@pytest.mark.parametrize('observation, action, ok', [
    ('10110', '01101', True),    # emergency, south-east: SE at two cells
    ('10110', '01100', False),   # the right move at one cell
    ('00110', '01100', True),    # no emergency: one cell
    ('00110', '01101', False),   # two cells without emergency
    ('00110', '11100', False),   # N and S cancel: east only
    ('01000', '11010', True),    # N + E + W: W cancels E, north at one cell
    ('01000', '10000', True),
    ('10001', '00011', True),    # west at two cells
    ('10001', '00001', False),   # a move flag in the speed bit's place is no move
])
def test_flat_correct(observation, action, ok):
    """Correct exactly when the move is the sensed direction and two cells under emergency."""
    assert flat_correct(observation, action) is ok


@pytest.mark.parametrize('action, move', [
    ('01101', ((1, -1), 2)), ('01100', ((1, -1), 1)), ('10000', ((0, 1), 1)),
    ('00011', ((-1, 0), 2)), ('10101', ((0, 0), 2))])
def test_flat_move_and_cells(action, move):
    """The first 4 bits are the move flags, the last the speed (1: two cells)."""
    assert move_and_cells(FLAT, action) == move


def test_hierarchy_move_and_cells():
    """LCS-1 moves one cell, LCS-2 two."""
    assert move_and_cells('lcs_1', '0110') == ((1, -1), 1)
    assert move_and_cells('lcs_2', '0110') == ((1, -1), 2)


@pytest.mark.parametrize('env_type', [1, 4])
def test_flat_records_rewards_and_world(env_type):
    """Each record's verdict, reward and measures follow flat_correct; the world is replayed."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=5, options=Options('flat'))
    assert list(experiment.lcs) == [FLAT]
    system = experiment.lcs[FLAT].system
    assert (system.condition_bits, system.action_bits) == (5, 5)
    replay = World(WorldConfig(env_type=env_type), stream_seed(5, 'world'))
    correct = 0
    steps = 1500
    for k in range(steps):
        assert replay.observation() == experiment.world.observation()
        record = experiment.step()
        assert record['step'] == k and record['lcs'] == FLAT
        action, observation = record['action'], record['observation']
        assert len(action) == 5 and record['lcs_c_action'] == action[4]
        assert record['lcs_correct'] is flat_correct(observation, action)
        assert record['lcs_c_correct'] is (action[4] == observation[0])
        assert record['lcs_reward'] == (3.0 if record['lcs_correct'] else -20.0)
        assert record['lcs_c_reward'] == 0.0
        result = replay.apply(*move_and_cells(FLAT, action))
        assert ('outcome' in record) == (result.outcome is not None)
        assert record.get('outcome') == result.outcome
        correct += record['lcs_correct']
    summary = experiment.program.summary()
    assert set(summary['performance']) == set(FLAT_MEASURES)
    for name in FLAT_MEASURES:
        assert summary['performance'][name]['responses'] == steps
        assert summary['performance'][name]['correct'] == correct
    assert system.counters['cycles'] == steps


def test_flat_and_hierarchy_share_the_world_stream():
    """The same seed gives both architectures the same first world (the same world stream)."""
    flat = Experiment(WorldConfig(env_type=2), seed=9, options=Options('flat'))
    hierarchy = Experiment(WorldConfig(env_type=2), seed=9)
    assert flat.world.state() == hierarchy.world.state()


def test_flat_learns_over_seeds():
    """The flat LCS learns the task: over 5 seeds its last block at 3,000 steps is >= 0.9."""
    lasts = []
    for seed in range(5):
        summary = Experiment(WorldConfig(env_type=2), seed=seed, options=Options('flat')).run(3000)
        lasts.append(summary['performance'][FLAT]['last_block'])
    assert sorted(lasts)[1] >= 0.9, lasts


@pytest.mark.parametrize('kwargs, text', [
    ({'architecture': 'tree'}, 'architecture'),
    ({'schedule': 'shaped'}, 'schedule'),
    ({'credit': 'later'}, 'credit'),
    ({'architecture': 'flat', 'schedule': 'modular'}, 'flat'),
    ({'architecture': 'flat', 'credit': 'bucket_brigade'}, 'flat'),
    ({'schedule': 'modular', 'credit': 'bucket_brigade'}, 'modular'),
    ({'pretrain_steps': 0}, 'pretrain_steps'),
    ({'population_period': True}, 'population_period'),
])
def test_invalid_options(kwargs, text):
    """An unknown or meaningless option is a ValueError naming it."""
    with pytest.raises(ValueError, match=text):
        Experiment(WorldConfig(), options=Options(**kwargs))
    options = {'architecture': 'hierarchy', 'schedule': 'holistic', 'credit': 'immediate',
               **kwargs}
    with pytest.raises(ValueError, match=text):
        check_options(**options)


# --- the modular schedule --------------------------------------------------------------------

@pytest.mark.parametrize('env_type', [1, 3])
def test_modular_schedule(env_type):
    """LCS-C is silent while LCS-1/2 learn; then their stores never change while frozen."""
    pretrain, steps = 400, 1600
    experiment = Experiment(WorldConfig(env_type=env_type), seed=1,
                            options=Options(schedule='modular', pretrain_steps=pretrain))
    frozen = None
    for k in range(steps):
        record = experiment.step()
        if k < pretrain:
            assert record['lcs_c_action'] == '' and record['lcs_c_reward'] == 0.0
            assert record['lcs'] == route(record['observation'][0])
            assert experiment.lcs['lcs_c'].system.counters['cycles'] == 0
        else:
            assert record['lcs_c_action'] in ('0', '1')
            assert record['lcs'] == route(record['lcs_c_action'])
        if k == pretrain - 1:
            frozen = {n: experiment.lcs[n].system.rules() for n in MOVERS}
        elif k >= pretrain:
            for name in MOVERS:
                assert experiment.lcs[name].system.rules() == frozen[name], (k, name)
                assert experiment.lcs[name].system.params.learning is False
    assert experiment.lcs['lcs_c'].system.params.learning is True
    performance = experiment.program.summary()['performance']
    assert performance['lcs_c']['responses'] == steps - pretrain
    assert performance['lcs_1']['responses'] + performance['lcs_2']['responses'] == steps
    assert performance['system']['responses'] == steps
    # LCS-C learns with the frozen LCSs.
    assert performance['lcs_c']['last_block'] >= 0.9


# --- the bucket brigade ----------------------------------------------------------------------

def hand_built(credit, direction_of=None):
    """Return an experiment whose stores hold one rule each (LCS-C always routes to LCS-1)."""
    params = {n: EXACT for n in LCS_NAMES}
    experiment = Experiment(WorldConfig(env_type=1), params=params, seed=0,
                            options=Options(credit=credit))
    experiment.lcs['lcs_c'].system.add_rule('#####', '0', 10.0)
    experiment.lcs['lcs_1'].system.add_rule('####', direction_of or '1100', 20.0)
    experiment.lcs['lcs_2'].system.add_rule('####', '1100', 20.0)
    return experiment


def strength(experiment, name):
    (rule,) = experiment.lcs[name].system.rules()
    return rule.strength


def test_bucket_brigade_payments_exact():
    """LCS-1's winner pays its bid to LCS-C's winner; the trainer pays LCS-1 only."""
    experiment = hand_built('bucket_brigade')
    s_c, s_1 = 10.0, 20.0
    for _ in range(6):
        observation = experiment.world.observation()
        record = experiment.step()
        b_c, b_1 = 0.1 * s_c, 0.1 * s_1
        ok = observation[0] == '0' and move_correct(observation[1:], '1100')
        reward = 3.0 if ok else -20.0
        assert record['lcs'] == 'lcs_1'
        assert record['lcs_c_reward'] == pytest.approx(b_1, abs=1e-12)
        assert record['lcs_reward'] == reward
        s_c, s_1 = s_c - b_c + b_1, s_1 - b_1 + reward
        assert strength(experiment, 'lcs_c') == pytest.approx(s_c, abs=1e-9)
        assert strength(experiment, 'lcs_1') == pytest.approx(s_1, abs=1e-9)
        assert strength(experiment, 'lcs_2') == 20.0
        assert experiment.lcs['lcs_c'].system.pending is False


def test_bucket_brigade_first_step_numbers():
    """Step 0, by hand: 10 - 1 + 2 = 11 for LCS-C; 20 - 2 + R for LCS-1, R judged as a whole."""
    experiment = hand_built('bucket_brigade')
    observation = experiment.world.observation()
    # Make LCS-1's rule move in the sensed direction: the whole step is right unless emergency.
    experiment = hand_built('bucket_brigade', observation[1:])
    record = experiment.step()
    assert record['lcs_correct'] is True
    reward = 3.0 if observation[0] == '0' else -20.0
    assert strength(experiment, 'lcs_c') == pytest.approx(11.0, abs=1e-12)
    assert strength(experiment, 'lcs_1') == pytest.approx(18.0 + reward, abs=1e-12)


def test_immediate_credit_exact():
    """Immediate: the trainer pays each winner for its own verdict; nothing passes between LCSs."""
    experiment = hand_built('immediate')
    observation = experiment.world.observation()
    experiment = hand_built('immediate', observation[1:])
    record = experiment.step()
    switch = 3.0 if observation[0] == '0' else -20.0
    assert (record['lcs_c_reward'], record['lcs_reward']) == (switch, 3.0)
    assert strength(experiment, 'lcs_c') == pytest.approx(10.0 - 1.0 + switch, abs=1e-12)
    assert strength(experiment, 'lcs_1') == pytest.approx(20.0 - 2.0 + 3.0, abs=1e-12)


def test_last_bid_is_the_bid_paid():
    """ClassifierSystem.last_bid is the bid its winner was charged (and none before a cycle)."""
    experiment = hand_built('immediate')
    system = experiment.lcs['lcs_1'].system
    assert system.last_bid is None
    system.act('1000')
    assert system.last_bid == pytest.approx(2.0)
    assert strength(experiment, 'lcs_1') == pytest.approx(18.0)


# --- population samples ----------------------------------------------------------------------

def test_population_rows():
    """A row every 100 cycles of each LCS; the last one equals the store at the end."""
    experiment = Experiment(WorldConfig(env_type=1), seed=2)
    experiment.run(1000)
    rows = experiment.population
    by_lcs = {n: [r for r in rows if r['lcs'] == n] for n in experiment.lcs}
    assert [r['cycle'] for r in by_lcs['lcs_c']] == list(range(100, 1001, 100))
    for name, system in ((n, r.system) for n, r in experiment.lcs.items()):
        cycles = [r['cycle'] for r in by_lcs[name]]
        assert cycles == list(range(100, system.counters['cycles'] + 1, 100))
        for row in by_lcs[name]:
            assert 1 <= row['distinct'] <= row['size'] <= system.params.max_size
            assert 0.0 <= row['mean_specificity'] <= 1.0
        counters = [(r['covered'], r['offspring'], r['removed']) for r in by_lcs[name]]
        assert counters == sorted(counters)  # cumulative
    lcs_c = experiment.lcs['lcs_c']
    assert by_lcs['lcs_c'][-1] == population_row('lcs_c', lcs_c.system, 999,
                                                 lcs_c.offspring_winners)
    assert 0 < lcs_c.offspring_winners <= 1000


def test_offspring_flag_and_winners():
    """GA children are flagged until replaced; a winner is counted when it is one."""
    params = Params(initial_size=30, max_size=60, ga_period=10, ga_fraction=0.4,
                    offspring_strength=1.0, covering=True, strength_floor=-1e9,
                    cover_all_actions=False, remove_punished_general=False,
                    protect_experienced=False)
    responder = Responder(ClassifierSystem(4, 4, params, seed=3))
    system = responder.system
    wins = 0
    for k in range(200):
        message = format(k % 16, '04b')
        responder.respond(message)
        if system.pending:
            assert system.winner_is_offspring == bool(system._offspring[system._pending])
            wins += system.winner_is_offspring
            system.reinforce(-0.5)  # the proven rules weaken: children get to win
        assert system.winner_is_offspring is False  # nothing pending
        flagged = int(system._offspring[:system.size].sum())
        assert flagged <= system.counters['offspring']
    assert system.counters['ga_runs'] > 0 and flagged > 0
    assert responder.offspring_winners == wins > 0
    # A rule added by hand (as covering adds one) is no offspring.
    assert not system._offspring[system.add_rule('1111', '0000')]


def test_population_row_by_hand():
    """Two equal rules and one general one: 3 rules, 2 distinct, specificity (4+4+0)/12."""
    experiment = hand_built('immediate')
    system = experiment.lcs['lcs_2'].system
    system.add_rule('1010', '0001', 1.0)
    system.add_rule('1010', '0001', 1.0)
    row = population_row('lcs_2', system, 7)
    assert row['size'] == 3 and row['distinct'] == 2 and row['step'] == 7
    assert row['mean_specificity'] == pytest.approx(8 / 12, abs=1e-6)


# --- the records of each option, as the supervisor's monitor checks them -----------------------

@pytest.mark.parametrize('options', [
    {}, {'architecture': 'flat'}, {'credit': 'bucket_brigade'},
    {'schedule': 'modular', 'pretrain_steps': 300}])
def test_check_record_takes_each_runs_records(options):
    """Every record of a run passes check_record with the run's Options (and follows the last)."""
    experiment = Experiment(WorldConfig(env_type=4), seed=2, options=Options(**options))
    previous = None
    for _ in range(800):
        record = experiment.step()
        record.pop('outcome', None)
        check_record(record, previous, Options(**options))
        previous = record


def test_check_record_refuses_what_the_run_cannot_make():
    """A flat record in a hierarchy run, a silent LCS-C after pretraining, wrong rewards."""
    def first(**options):
        record = Experiment(WorldConfig(env_type=1), seed=0, options=Options(**options)).step()
        record.pop('outcome', None)
        return record

    flat = first(architecture='flat')
    check_record(flat, options=Options('flat'))
    with pytest.raises(ValueError):
        check_record(flat)
    with pytest.raises(ValueError, match='lcs_c_reward'):
        check_record({**flat, 'lcs_c_reward': 1.0}, options=Options('flat'))
    with pytest.raises(ValueError, match='lcs'):
        check_record({**flat, 'lcs_c_action': str(1 - int(flat['action'][4]))},
                     options=Options('flat'))
    silent = first(schedule='modular', pretrain_steps=5)
    assert silent['lcs_c_action'] == ''
    check_record(silent, options=Options(schedule='modular', pretrain_steps=5))
    for options in (Options(), Options(schedule='modular', pretrain_steps=1)):
        with pytest.raises(ValueError, match='lcs_c_action'):
            check_record({**silent, 'step': 1}, options=options)
    with pytest.raises(ValueError, match='lcs_c_reward'):
        check_record({**silent, 'lcs_c_reward': 3.0},
                     options=Options(schedule='modular', pretrain_steps=5))
    brigade = first(credit='bucket_brigade')
    options = Options(credit='bucket_brigade')
    check_record(brigade, options=options)
    check_record({**brigade, 'lcs_c_reward': -0.25}, options=options)  # any finite payment
    with pytest.raises(ValueError, match='lcs_c_reward'):
        check_record({**brigade, 'lcs_c_reward': math.nan}, options=options)
    with pytest.raises(ValueError, match='lcs_reward'):
        check_record({**brigade, 'lcs_reward': -brigade['lcs_reward']}, options=options)


@pytest.mark.parametrize('kwargs, name', [
    ({'architecture': 'tree'}, 'architecture'), ({'pretrain_steps': 0}, 'pretrain_steps'),
    ({'architecture': 'flat', 'credit': 'bucket_brigade'}, 'architecture'),
    ({'schedule': 'modular', 'credit': 'bucket_brigade'}, 'schedule'),
    ({'population_period': 0}, 'population_period')])
def test_options_name_the_parameter(kwargs, name):
    """Options (the nodes' experiment.* parameters) refuse what check_options refuses, by name."""
    with pytest.raises(ValueError, match=f'^parameter {name}: '):
        Options(**kwargs)
