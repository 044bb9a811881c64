"""
Tests of the two-level hierarchy and the pure experiment loop (core.roles, core.experiment).

The learning tests run LCS-C, LCS-1 and LCS-2 with the default Params on each environment type
(seeds 0-9, 2,000 steps each) and check that each LCS learns its behaviour.
"""

import collections
import functools
import importlib.util
import os
import re
import zlib

from helpers import best_rule
import pytest
from rmlgs_ros.core.classifier import ClassifierSystem, Params, PRESETS
from rmlgs_ros.core.experiment import Experiment, Responder
from rmlgs_ros.core.record import applied_fields, check_record, disagreements, make_record
from rmlgs_ros.core.reinforcement import move_correct, TrainerConfig
from rmlgs_ros.core.roles import LCS_NAMES, MOVERS, route, SPECS, stream_seed
from rmlgs_ros.core.world import move_of, walk, WorldConfig

DIRECTIONS = ('0000', '1000', '1100', '0100', '0110', '0010', '0011', '0001', '1001')
FIELDS = {'step', 'goal', 'light', 'robots', 'active', 'observation', 'lcs_c_action', 'lcs',
          'action', 'applied', 'robot_after', 'light_after', 'lcs_c_reward', 'lcs_reward',
          'lcs_c_correct', 'lcs_correct'}
# 'outcome' is added when an episode ended; 'episode' was in the record in an earlier version.
OPTIONAL = {'outcome', 'episode'}
TRAINER = TrainerConfig(reward=3.0, punishment=-20.0, block=50)


def world_config(env_type):
    """Return the paper's world for ``env_type``, with every value given."""
    return WorldConfig(env_type=env_type, width=20, height=20, goal=(10, 10),
                       light_move_probability=0.5, emergency_distance=4,
                       robot_starts=((0, 0), (19, 0), (0, 19)))


# --- the pieces ------------------------------------------------------------------------------

def test_specs_and_route():
    """LCS-C: 5 bits in, 1 out; LCS-1/LCS-2: 4 in, 4 out, moving 1 and 2 cells; '1' -> LCS-2."""
    assert {k: (s.condition_bits, s.action_bits, s.cells) for k, s in SPECS.items()} == \
        {'lcs_c': (5, 1, 0), 'lcs_1': (4, 4, 1), 'lcs_2': (4, 4, 2)}
    assert route('0') == 'lcs_1' and route('1') == 'lcs_2'


def test_stream_seed_is_stable_and_distinct():
    """Each component's stream seed is [seed, crc32(name)]: stable, different per component."""
    assert stream_seed(7, 'world') == [7, zlib.crc32(b'world')]
    assert stream_seed(7, 'lcs_1') == stream_seed(7, 'lcs_1')
    seeds = {tuple(stream_seed(3, name)) for name in ('world', *LCS_NAMES)}
    assert len(seeds) == 4


def test_responder_always_answers_and_refuses_stray_rewards():
    """No match (covering off) gives all zeros and no reward; a match is paid as usual."""
    system = ClassifierSystem(4, 4, Params(initial_size=0, covering=False, sigma_bid=0.0,
                                           tax_life=0.0, tax_bid=0.0, c_bid=0.1))
    responder = Responder(system)
    assert responder.respond('1000') == '0000'
    assert responder.reward(3.0) is False
    system.add_rule('1###', '1000', 10.0)
    assert responder.respond('1000') == '1000'
    assert responder.reward(3.0) is True
    assert system.rules()[0].strength == pytest.approx(10.0 - 1.0 + 3.0, rel=1e-12)
    assert responder.reward(3.0) is False
    assert system.rules()[0].strength == pytest.approx(12.0, rel=1e-12)


def test_make_record_fields():
    """make_record copies the positions as lists and keeps the decisions and verdicts."""
    state = {'step': 4, 'episode': 2, 'goal': (10, 10), 'light': (3, 4),
             'robots': [(1, 1), (5, 5), (9, 9)], 'active': 1}
    record = make_record(4, state, '01100', '0', 'lcs_1', '1100', (3.0, -20.0), (True, False),
                         applied_fields((1, 1), 1, (6, 6), (3, 3)))
    assert record.pop('episode', 2) == 2
    assert record == {'step': 4, 'goal': [10, 10], 'light': [3, 4],
                      'robots': [[1, 1], [5, 5], [9, 9]], 'active': 1, 'observation': '01100',
                      'lcs_c_action': '0', 'lcs': 'lcs_1', 'action': '1100',
                      'applied': [1, 1], 'robot_after': [6, 6], 'light_after': [3, 3],
                      'lcs_c_reward': 3.0, 'lcs_reward': -20.0, 'lcs_c_correct': True,
                      'lcs_correct': False}


def test_disagreements_name_a_move_other_than_the_action_and_a_jump():
    """The world applied another move; the positions are not where the last step left them."""
    state = {'goal': (10, 10), 'light': (3, 4), 'robots': [(1, 1)], 'active': 0}
    first = make_record(0, state, '01100', '0', 'lcs_1', '1100', (3.0, 3.0), (True, True),
                        applied_fields((1, 1), 1, (2, 2), (3, 4)))
    assert check_record(first) and disagreements(first) == []
    wrong = make_record(1, {**state, 'robots': [(2, 2)]}, '01100', '0', 'lcs_1', '1100',
                        (3.0, 3.0), (True, True), applied_fields((-1, 0), 1, (1, 2), (4, 5)))
    assert check_record(wrong, first)
    assert [d.split(':')[0] for d in disagreements(wrong, first)] == ['step 1']
    assert 'applied [-1, 0]' in disagreements(wrong, first)[0]
    jumped = {**wrong, 'robots': [[5, 2]], 'applied': [1, 1], 'robot_after': [6, 3]}
    assert 'not where step 0 left them' in disagreements(jumped, first)[0]
    caught = {**first, 'robot_after': [3, 4], 'light_after': [3, 4], 'applied': [2, 2]}
    assert disagreements(jumped, caught) == []  # a new episode may start anywhere
    for bad in ({**first, 'applied': [1, 2]}, {**first, 'robot_after': [3, 2]},
                {**first, 'light_after': [5, 4]}, {**first, 'applied': [1]}):
        with pytest.raises(ValueError):
            check_record(bad)


# --- the loop --------------------------------------------------------------------------------

def records(seed, steps, env_type=4, params=None):
    """Run an experiment; return its records and summary."""
    experiment = Experiment(world_config(env_type), TRAINER, params, seed=seed)
    out = []
    summary = experiment.run(steps, out.append)
    return out, summary


def test_same_seed_same_records():
    """Two experiments with the same seed give identical records; another seed differs."""
    a, b, c = records(11, 300), records(11, 300), records(12, 300)
    assert a == b
    assert a[0] != c[0]


def test_records_have_all_fields_and_agree_with_the_rules():
    """Every record has every field, and its verdicts, rewards and routing are consistent."""
    out, summary = records(5, 600)
    episode, ended = 0, 0
    for i, record in enumerate(out):
        assert FIELDS <= set(record) <= FIELDS | OPTIONAL
        assert record['step'] == i and record.get('episode', episode) == episode
        assert record['goal'] == [10, 10] and len(record['robots']) == 3
        robot, light = record['robots'][record['active']], record['light']
        near = max(abs(light[0] - 10), abs(light[1] - 10)) <= 4
        flags = (light[1] > robot[1], light[0] > robot[0], light[1] < robot[1],
                 light[0] < robot[0])
        assert record['observation'] == ('1' if near else '0') + \
            ''.join('1' if f else '0' for f in flags)
        assert re.fullmatch('[01]', record['lcs_c_action'])
        assert re.fullmatch('[01]{4}', record['action'])
        assert record['lcs'] == ('lcs_2' if record['lcs_c_action'] == '1' else 'lcs_1')
        assert record['lcs_c_correct'] == (record['lcs_c_action'] == record['observation'][0])
        assert record['lcs_correct'] == (move_of(record['action'])
                                         == move_of(record['observation'][1:]))
        assert record['lcs_c_reward'] == (3.0 if record['lcs_c_correct'] else -20.0)
        assert record['lcs_reward'] == (3.0 if record['lcs_correct'] else -20.0)
        # What the world applied is what the action means, and the robot went there.
        (dx, dy), cells = move_of(record['action']), SPECS[record['lcs']].cells
        assert record['applied'] == [dx * cells, dy * cells]
        assert tuple(record['robot_after']) == walk(tuple(robot), (dx, dy), cells,
                                                    tuple(light), 20, 20)
        previous = out[i - 1] if i else None
        check_record({k: v for k, v in record.items() if k != 'outcome'},
                     previous and {k: v for k, v in previous.items() if k != 'outcome'})
        assert disagreements(record, previous) == []
        if 'outcome' in record:
            assert record['outcome'] in ('caught', 'goal')
            episode += 1
            ended += 1
    assert ended > 5
    assert summary['episodes'] == ended
    perf = summary['performance']
    assert perf['lcs_c']['responses'] == perf['system']['responses'] == 600
    assert perf['lcs_1']['responses'] + perf['lcs_2']['responses'] == 600
    assert perf['lcs_c']['correct'] == sum(r['lcs_c_correct'] for r in out)
    assert perf['system']['correct'] == sum(r['lcs_c_correct'] and r['lcs_correct'] for r in out)
    assert summary['caught'] == sum(r.get('outcome') == 'caught' for r in out)


def test_params_reach_each_lcs():
    """An LCS-C with no rules and no covering always answers '0', so LCS-1 always moves."""
    params = {'lcs_c': Params(initial_size=0, covering=False)}
    out, summary = records(2, 200, env_type=1, params=params)
    assert {r['lcs_c_action'] for r in out} == {'0'} and {r['lcs'] for r in out} == {'lcs_1'}
    assert summary['performance']['lcs_2']['responses'] == 0
    experiment = Experiment(world_config(1), TRAINER, params, seed=2)
    experiment.run(10)
    assert experiment.lcs['lcs_c'].system.size == 0
    assert experiment.lcs['lcs_c'].system.counters['no_match'] == 10
    assert experiment.lcs['lcs_c'].system.counters['rewards'] == 0


# --- learning --------------------------------------------------------------------------------

STEPS, SEEDS = 2000, range(10)
# Messages an LCS must have answered at least this often before its rules are judged.
SEEN = 10
# How many messages each LCS must have learned, per environment type. With a fixed start the
# robot begins in the corner (0, 0), so the light is almost always north or east of it: LCS-1
# sees only north, north-east and east often (the other directions ~0-20 times in 2,000 steps).
MIN_LEARNED = {1: {'lcs_c': 5, 'lcs_1': 2, 'lcs_2': 3}, 2: {'lcs_c': 10, 'lcs_1': 5, 'lcs_2': 5},
               3: {'lcs_c': 5, 'lcs_1': 5, 'lcs_2': 5}, 4: {'lcs_c': 10, 'lcs_1': 5, 'lcs_2': 5}}


@functools.lru_cache(maxsize=None)
def learned(env_type, **params):
    """Run seeds 0-9 for 2,000 steps; per seed: first perfect block per LCS, messages, rules."""
    runs = []
    engine = dict.fromkeys(SPECS, Params(**params))
    for seed in SEEDS:
        experiment = Experiment(world_config(env_type), TRAINER, engine, seed=seed)
        seen = {name: collections.Counter() for name in SPECS}
        first = {}
        for step in range(1, STEPS + 1):
            record = experiment.step()
            seen['lcs_c'][record['observation']] += 1
            seen[record['lcs']][record['observation'][1:]] += 1
            for name in SPECS:
                if name not in first and \
                        experiment.program.performance[name].last_block == 1.0:
                    first[name] = step
        runs.append((first, seen, {name: r.system for name, r in experiment.lcs.items()}))
    return runs


@pytest.mark.parametrize('env_type', [1, 2, 3, 4])
def test_each_lcs_reaches_a_perfect_block(env_type):
    """Each LCS has a block of 50 responses all right within 2,000 steps in >= 9 of 10 seeds."""
    runs = learned(env_type)
    for name in SPECS:
        firsts = [first.get(name) for first, _, _ in runs]
        assert sum(f is not None for f in firsts) >= 9, (name, firsts)


def judge(name, system, seen):
    """Return (messages judged, messages whose strongest matching rule answers wrongly)."""
    messages = [e + d for e in '01' for d in DIRECTIONS] if name == 'lcs_c' else DIRECTIONS[1:]
    judged, wrong = [], []
    for message in messages:
        rule = best_rule(system, message)
        if rule is None or rule.strength <= system.params.initial_strength \
                or seen[message] < SEEN:
            continue
        judged.append(message)
        if name == 'lcs_c':
            ok = rule.action == message[0]
        else:
            ok = move_correct(message, rule.action)
        if not ok:
            wrong.append((message, rule))
    return judged, wrong


@pytest.mark.parametrize('env_type', [1, 2, 3, 4])
def test_strongest_rules_give_the_right_answers(env_type):
    """
    After 2,000 steps the highest-bid matching rule answers right.

    Judged: every message (LCS-C: 18, emergency bit x 9 directions; LCS-1/LCS-2: the 8 non-zero
    directions) that the LCS answered at least SEEN times and whose strongest matching rule is
    stronger than initial_strength. In >= 9 of 10 seeds all of them are right, and at least
    MIN_LEARNED of them were judged.
    """
    for name in SPECS:
        good, report = right_seeds(learned(env_type), env_type, name)
        assert good >= 9, (name, report)


def right_seeds(runs, env_type, name):
    """Return in how many runs every judged message of ``name`` is right, and the judgements."""
    good, report = 0, []
    for seed, (_, seen, systems) in zip(SEEDS, runs):
        judged, wrong = judge(name, systems[name], seen[name])
        good += not wrong and len(judged) >= MIN_LEARNED[env_type][name]
        report.append((seed, len(judged), wrong))
    return good, report


def test_dropping_children_the_record_shows_wrong_keeps_the_strongest_rules_right():
    """
    Without ``ga_drop_known_wrong`` the strongest rules of env 1 are wrong in 2 seeds of 10.

    The niche GA breeds general children from the frequent directions; a child that the record of
    another direction shows wrong is not added (``ga_drop_known_wrong``), else it can be the
    strongest rule there (measured: LCS-1 right in 10 of 10 seeds with it, 8 without).
    """
    for drop in (True, False):
        runs = learned(1, ga_drop_known_wrong=drop)
        good = {name: right_seeds(runs, 1, name)[0] for name in SPECS}
        assert (min(good.values()) >= 9) == drop, (drop, good)


# --- no forgetting, and LCS-C's generalisation ---------------------------------------------

GENERAL_SEEDS = range(10)
GENERAL_STEPS = 3000
MOVES = DIRECTIONS[1:]  # the 8 directions the detectors report while the light is not caught


@functools.lru_cache(maxsize=None)
def general_runs(**params):
    """Env 1 (fixed start: several messages never come), seeds 0-9, 3,000 steps each."""
    runs = []
    for seed in GENERAL_SEEDS:
        experiment = Experiment(world_config(1), TRAINER, seed=seed,
                                params=dict.fromkeys(SPECS, Params(**params)))
        right = {name: set() for name in SPECS}
        first_perfect, forgetting = {}, 0
        for step in range(GENERAL_STEPS):
            record = experiment.step()
            for name, ok, message in (
                    ('lcs_c', record['lcs_c_correct'], record['observation']),
                    (record['lcs'], record['lcs_correct'], record['observation'][1:])):
                if ok:
                    right[name].add(message)
                elif name in first_perfect and message in right[name]:
                    forgetting += 1
                if name not in first_perfect and \
                        experiment.program.performance[name].last_block == 1.0:
                    first_perfect[name] = step
        runs.append((right, forgetting, experiment.lcs['lcs_c'].system))
    return runs


def test_no_forgetting_after_the_first_perfect_block():
    """
    An LCS hardly ever errs, after its first perfect block, on an input it had answered right.

    The target is at most 20 such mistakes in 40 runs of 20,000 steps (scripts/bench_learning.py
    measures it); here, 10 runs of 3,000 steps may have at most 2 (measured: 0).
    """
    forgetting = [forgetting for _, forgetting, _ in general_runs()]
    assert sum(forgetting) <= 2, forgetting


def test_removing_known_wrong_rules_stops_the_forgetting():
    """
    Forgetting is a proven rule outbid by an overgeneral GA child; remove_known_wrong removes it.

    The panmictic GA breeds such children (the niche GA does not add them); ten times as often
    as its preset's (``ga_period`` 10), so that it does within 3,000 steps: with
    ``remove_known_wrong``, at most 2 in the 10 runs (measured: 0); without it, at least 10
    (measured: 23).
    """
    panmictic = {**PRESETS['panmictic'], 'ga_period': 10}
    kept = [forgetting for _, forgetting, _ in general_runs(**panmictic)]
    lost = [forgetting for _, forgetting, _ in general_runs(**{**panmictic,
                                                               'remove_known_wrong': False})]
    assert sum(kept) <= 2 and sum(lost) >= 10, (kept, lost)


def test_lcs_c_generalises_to_messages_it_never_saw():
    """
    LCS-C's highest-bid rule answers the messages it answered right, and most it never saw.

    The 16 messages the detectors can send (emergency bit x 8 directions): a table knows nothing
    of an unseen one (half right by chance); the general rules (``1#### -> 1``, ``0#### -> 0``
    and their more specific consistent kin) answer them. Over the 10 seeds at least 2 in 3
    unseen messages must be answered right (measured: 20 of 27).
    """
    unseen = good = known = lost = 0
    for right, _, system in general_runs():
        for message in (e + d for e in '01' for d in MOVES):
            ok = best_rule(system, message).action == message[0]
            if message in right['lcs_c']:
                known += 1
                lost += not ok
            else:
                unseen += 1
                good += ok
    assert lost <= 2 and known >= len(GENERAL_SEEDS) * 10, (lost, known)
    assert unseen >= len(GENERAL_SEEDS) * 2 and 3 * good >= 2 * unseen, (good, unseen)


def test_the_paper_preset_discovers_by_its_ga_alone_in_the_hierarchy():
    """The paper preset: random initial rules, then only the GA's children; the stores grow."""
    experiment = Experiment(world_config(4), TRAINER, seed=3, preset='paper')
    experiment.run(1000)
    for name, lcs in experiment.lcs.items():
        system, c = lcs.system, lcs.system.counters
        assert system.params == Params.preset('paper'), name
        assert c['covered'] == 0 and c['offspring'] > 0, (name, c)
        assert system.size == system.params.initial_size + c['offspring'] - c['removed']
        assert system.params.initial_size < system.size <= system.params.max_size


def general_mistakes(**params):
    """Return the LCS-1 and LCS-2 mistakes a general rule won: env 3, 5 seeds."""
    count = 0
    for seed in range(5):
        engine = Params(**params)
        experiment = Experiment(world_config(3), TRAINER, dict.fromkeys(SPECS, engine), seed)
        general = {}  # LCS -> whether its last winner was a general rule
        for name in MOVERS:
            def respond(message, lcs=experiment.lcs[name], name=name):
                action = Responder.respond(lcs, message)
                winner = lcs.system.pending_winner
                general[name] = winner is not None and winner.specificity < 4
                return action
            experiment.lcs[name].respond = respond
        for _ in range(2000):
            record = experiment.step()
            count += not record['lcs_correct'] and general[record['lcs']]
    return count


def test_untested_generality_costs_the_movers_no_mistake():
    """
    The niche GA's general children win no LCS-1 or LCS-2 mistake with ``prove_generality``.

    Each direction has its own answer: a child generalised from one direction is wrong on the
    others. Its generality untested, it does not win there (measured: 0); without that, such
    children win mistakes (measured: 36 in the 5 runs).
    """
    assert general_mistakes() == 0
    assert general_mistakes(prove_generality=False) >= 10


def bench_learning():
    """Return the module of scripts/bench_learning.py."""
    path = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'scripts',
                        'bench_learning.py')
    spec = importlib.util.spec_from_file_location('bench_learning', path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_prior_free_expectation_by_hand():
    """
    The benchmark's expectation for a learner that generalises nothing, worked out by hand.

    LCS-1 on north (``1000``: ``1000`` and ``1101`` are right, 14 of 16 wrong), had 3 times:
    14/16 + 14*13/(16*15) + 14*13*12/(16*15*14); on north-east (1 right), once: 15/16. LCS-C
    (1 of 2 right) on any message had at least once: 1/2.
    """
    bench = bench_learning()
    had = collections.Counter({'1000': 3, '1100': 1})
    assert bench.prior_free('lcs_1', had) == pytest.approx(
        14 / 16 + 14 * 13 / (16 * 15) + 14 * 13 * 12 / (16 * 15 * 14) + 15 / 16)
    assert bench.prior_free('lcs_c', collections.Counter({'10000': 5, '01100': 1})) == 1.0


def test_the_one_bit_bound_by_hand():
    """
    LCS-C's one-bit bound: the majority of the input bits still consistent answers each message.

    ``11000`` (emergency: the answer is 1): bits 0 and 1 say 1, the three others 0, a mistake;
    ``01000`` (answer 0): bit 0 says 0, bit 1 says 1, a tie, half a mistake; then only bit 0 is
    left, and no more mistakes.
    """
    bound = bench_learning().OneBit()
    for observation in ('11000', '01000', '10111', '00110'):
        bound.see(observation)
    assert bound.mistakes == 1.5 and bound.bits == [0]


def test_the_speed_mode_prints_the_ratio_to_the_table():
    """``--speed``: each env type's steps/s of rmlgs and the table and their ratio, measured."""
    bench, engines = bench_learning(), []
    make = bench.make_experiment
    bench.make_experiment = lambda *args: engines.append(args[3]) or make(*args)
    lines = bench.speed_lines([1], steps=30, pairs=2, overrides={'ga_period': 0})
    assert engines == [{'ga_period': 0}] * 4  # the engine of --preset and --set
    assert lines[0].startswith('speed: 30 steps, seed 1, 2 pairs') and len(lines) == 2
    found = re.fullmatch(r'env 1: rmlgs (\d+) \[(\d+)-(\d+)\]; table (\d+) \[(\d+)-(\d+)\]; '
                         r'rmlgs / table ([\d.]+) \[([\d.]+)-([\d.]+)\]', lines[1])
    assert found, lines[1]
    rmlgs, low, high, table, _, _, ratio, least, most = (float(v) for v in found.groups())
    assert 0 < low <= rmlgs <= high and table > 0 and 0 < least <= ratio <= most
