"""
Tests of the classifier system (rmlgs_ros.core.classifier, the paper's section 3).

Stores are built by hand (``initial_size=0``, no bid noise) and the expected strengths are worked
out by hand in each test, so the tests check the arithmetic, not a copy of it.
"""

import collections
import dataclasses
import json
import math
import os
import re

from helpers import best_rule, matches
import numpy as np
import pytest
from rmlgs_ros.core.classifier import (ClassifierSystem, Cycle, MessageList, NoPendingActionError,
                                       Params, PRESETS)
from rmlgs_ros.core.reinforcement import move_correct

REL = 1e-12
# The 9 directions of the light that the detectors can report (none, N, NE, E, SE, S, SW, W, NW).
DIRECTIONS = ('0000', '1000', '1100', '0100', '0110', '0010', '0011', '0001', '1001')


BASE = {'action_set': False, 'others_punishment': 0.0, 'cover_all_actions': False,
        'punish_removes': True, 'protect_experienced': False, 'pay_specificity': True,
        'ga_drop_copies': False, 'remove_punished_general': False, 'remove_known_wrong': False}


def quiet(**values):
    """
    Return Params for a hand-built store: no random rules, no bid noise, no GA, no covering.

    The values the hand computations use are all given here, so a change of a default
    does not change these tests. The learning mechanisms added to the paper's are off (``BASE``:
    the winner alone pays the whole bid and is reinforced, punished rules are removed, covering
    makes one rule when nothing matches), and the GA, when a test runs it, is the paper's
    (panmictic); ``learning()`` turns the mechanisms on for their own tests.
    """
    base = {'initial_size': 0, 'sigma_bid': 0.0, 'ga_period': 0, 'covering': False,
            'c_bid': 0.1, 'bid1': 1.0, 'bid2': 0.0, 'tax_life': 0.005, 'tax_bid': 0.01,
            'initial_strength': 10.0, 'max_size': 200, 'strength_floor': 0.0,
            'ga_niche': False, 'subsume_after': 0, 'offspring_strength': 0.5, **BASE}
    base.update(values)
    return Params(**base)


def system(condition_bits=4, action_bits=4, seed=0, **values):
    """Return a ClassifierSystem with ``quiet(**values)``."""
    return ClassifierSystem(condition_bits, action_bits, quiet(**values), seed=seed)


def strengths(cs):
    """Return the strengths of the store, in store order."""
    return [r.strength for r in cs.rules()]


def random_message(gen, bits):
    """Return a random message of ``bits`` bits from the numpy Generator ``gen``."""
    return ''.join(str(b) for b in gen.integers(0, 2, bits))


# --- Params ----------------------------------------------------------------------------------

BAD_PARAMS = [
    ('c_bid', 0.0), ('c_bid', 1.5), ('c_bid', -0.1), ('c_bid', math.nan), ('c_bid', math.inf),
    ('c_bid', '0.1'), ('bid1', -1.0), ('bid2', -0.5), ('sigma_bid', -0.01),
    ('tax_life', 1.0), ('tax_life', -0.001), ('tax_bid', 1.0), ('tax_bid', -0.5),
    ('initial_strength', 0.0), ('initial_strength', -3.0), ('max_size', 0), ('max_size', 10.0),
    ('initial_size', -1), ('initial_size', 10 ** 9), ('p_hash', 1.01), ('p_hash', -0.1),
    ('cover_p_hash', 2.0), ('ga_period', -1), ('ga_fraction', 1.5), ('p_crossover', -0.1),
    ('p_mutation', 1.1), ('offspring_strength', 0.0), ('offspring_strength', 1.5),
    ('replacement', 'random'), ('replacement', 3), ('crowding_factor', 0),
    ('crowding_subpop', 0), ('message_list_size', 0), ('covering', 1), ('learning', 'yes'),
    ('strength_floor', math.nan), ('ga_period', True),
]


@pytest.mark.parametrize('name, value', BAD_PARAMS)
def test_params_reject_bad_value_naming_it(name, value):
    """Every out-of-range or mistyped value raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=rf'parameter {name}\b'):
        Params(**{name: value})


def test_params_bid1_and_bid2_both_zero_is_rejected():
    """A bid that is always zero (bid1 = bid2 = 0) is refused, naming bid2."""
    with pytest.raises(ValueError, match=r'parameter bid2\b'):
        Params(bid1=0.0, bid2=0.0)


def test_params_defaults_are_valid_and_round_trip():
    """Defaults validate; to_dict / from_dict is the identity; ints are accepted for floats."""
    p = Params()
    assert Params.from_dict(p.to_dict()) == p
    q = Params.from_dict({'c_bid': 1, 'tax_life': 0, 'max_size': 7, 'initial_size': 7})
    assert q.c_bid == 1.0 and isinstance(q.c_bid, float)
    assert q.tax_life == 0.0 and q.max_size == 7


def test_params_from_dict_rejects_unknown_names():
    """from_dict names every unknown parameter."""
    with pytest.raises(ValueError, match='unknown classifier-system parameter.*bogus.*cbid'):
        Params.from_dict({'c_bid': 0.1, 'cbid': 0.2, 'bogus': 1})


@pytest.mark.parametrize('bits', [0, 65, -1, '4', 4.0, None])
def test_system_rejects_bad_bit_counts(bits):
    """condition_bits and action_bits must be integers from 1 to 64."""
    with pytest.raises(ValueError, match='condition_bits'):
        ClassifierSystem(bits, 4, quiet())
    with pytest.raises(ValueError, match='action_bits'):
        ClassifierSystem(4, bits, quiet())


# --- matching, specificity, bids -------------------------------------------------------------

def test_matching_of_hash_zero_and_one():
    """'#' matches either bit, '0' and '1' only themselves."""
    cs = system()
    for condition in ('####', '1###', '#0#1', '1001', '0000', '##1#'):
        cs.add_rule(condition, '0000')
    assert list(cs.match('1001')) == [0, 1, 2, 3]
    assert list(cs.match('0000')) == [0, 4]
    assert list(cs.match('1011')) == [0, 1, 2, 5]
    assert list(cs.match('0111')) == [0, 5]


def test_specificity_counts_non_hash_positions():
    """A rule's specificity is its number of 0/1 positions."""
    cs = system(condition_bits=6)
    for condition, spec in (('######', 0), ('1#####', 1), ('#0#1##', 2), ('101010', 6)):
        i = cs.add_rule(condition, '0000')
        assert cs.rules()[i].condition == condition
        assert cs.rules()[i].specificity == spec


def test_bids_follow_the_formula():
    """B = c_bid * (bid1 + bid2 * specificity) * S."""
    cs = system(c_bid=0.2, bid1=0.5, bid2=0.25)
    cs.add_rule('####', '0000', 10.0)
    cs.add_rule('1#0#', '0000', 4.0)
    cs.add_rule('1101', '0000', 2.0)
    expected = [0.2 * 0.5 * 10.0, 0.2 * (0.5 + 0.25 * 2) * 4.0, 0.2 * (0.5 + 0.25 * 4) * 2.0]
    assert list(cs.bids([0, 1, 2])) == pytest.approx(expected, rel=REL)


def test_highest_bid_wins_with_noise_off():
    """The rule with the highest bid wins; specificity counts when bid2 > 0."""
    cs = system(bid2=0.5)
    cs.add_rule('####', '0001', 12.0)   # B = 0.1 * 1.0 * 12 = 1.2
    cs.add_rule('1###', '0010', 9.0)    # B = 0.1 * 1.5 * 9 = 1.35
    cs.add_rule('1#0#', '0100', 7.0)    # B = 0.1 * 2.0 * 7 = 1.4 (the highest)
    cs.add_rule('0###', '1000', 50.0)   # does not match
    assert cs.act('1000') == '0100'
    cs2 = system(bid2=0.0)             # without specificity the strongest matching rule wins
    cs2.add_rule('####', '0001', 12.0)
    cs2.add_rule('1###', '0010', 9.0)
    cs2.add_rule('0###', '1000', 50.0)
    assert cs2.act('1000') == '0001'


def test_only_winner_pays_and_taxes_apply():
    """Only the winner pays its bid; life tax on every rule, bid tax on every bidder."""
    cs = system(tax_life=0.01, tax_bid=0.02)
    cs.add_rule('1###', '0001', 10.0)   # bidder, wins (B = 1.0)
    cs.add_rule('#0##', '0010', 5.0)    # bidder, loses (B = 0.5)
    cs.add_rule('0###', '0100', 20.0)   # not a bidder
    assert cs.act('1000') == '0001'
    assert strengths(cs) == pytest.approx([
        10.0 - 0.01 * 10.0 - 0.02 * 10.0 - 1.0,
        5.0 - 0.01 * 5.0 - 0.02 * 5.0,
        20.0 - 0.01 * 20.0], rel=REL)


def test_reward_and_punishment_go_to_previous_winner():
    """reinforce(R) adds R to the last winner only, R > 0 a reward and R < 0 a punishment."""
    cs = system(tax_life=0.0, tax_bid=0.0)
    cs.add_rule('1###', '0001', 10.0)
    cs.add_rule('0###', '0010', 10.0)
    assert cs.act('1000') == '0001'
    cs.reinforce(2.5)
    assert strengths(cs) == pytest.approx([10.0 - 1.0 + 2.5, 10.0], rel=REL)
    assert cs.act('0000') == '0010'
    cs.reinforce(-4.0)
    assert strengths(cs) == pytest.approx([11.5, 10.0 - 1.0 - 4.0], rel=REL)
    assert cs.counters['rewards'] == 1 and cs.counters['punishments'] == 1


def test_strength_update_over_two_cycles_exactly():
    """S(t+1) = S(t) - B(t) + R(t) - T(t) on a 3-rule store over two cycles."""
    cs = system(c_bid=0.1, bid1=1.0, bid2=0.5, tax_life=0.005, tax_bid=0.01)
    cs.add_rule('1###', '0001', 10.0)
    cs.add_rule('10##', '0010', 8.0)
    cs.add_rule('0###', '0100', 12.0)
    # Cycle 1, '1000': rules 0 and 1 bid 0.1*1.5*10 = 1.5 and 0.1*2.0*8 = 1.6; rule 1 wins.
    assert cs.act('1000') == '0010'
    s0 = 10.0 - 0.005 * 10.0 - 0.01 * 10.0
    s1 = 8.0 - 0.005 * 8.0 - 0.01 * 8.0 - 1.6
    s2 = 12.0 - 0.005 * 12.0
    assert strengths(cs) == pytest.approx([s0, s1, s2], rel=REL)
    assert strengths(cs) == pytest.approx([9.85, 6.28, 11.94], rel=REL)
    cs.reinforce(3.0)
    s1 += 3.0
    assert strengths(cs) == pytest.approx([9.85, 9.28, 11.94], rel=REL)
    # Cycle 2, '1100': only rule 0 matches; it bids 0.1 * 1.5 * 9.85 = 1.4775 and wins.
    assert cs.act('1100') == '0001'
    s0, s1, s2 = s0 - 0.005 * s0 - 0.01 * s0 - 0.15 * s0, s1 - 0.005 * s1, s2 - 0.005 * s2
    assert strengths(cs) == pytest.approx([s0, s1, s2], rel=REL)
    assert strengths(cs) == pytest.approx([8.22475, 9.2336, 11.8803], rel=REL)
    cs.reinforce(-2.0)
    assert strengths(cs) == pytest.approx([6.22475, 9.2336, 11.8803], rel=REL)
    assert cs.counters['cycles'] == 2


def test_learning_off_changes_no_strength():
    """With learning off the winner is the highest bid and no strength changes."""
    cs = system(learning=False, sigma_bid=0.5)
    cs.add_rule('1###', '0001', 10.0)
    cs.add_rule('1###', '0010', 10.5)
    for _ in range(20):
        assert cs.act('1111') == '0010'
        cs.reinforce(-100.0)
    assert strengths(cs) == [10.0, 10.5]


# --- rewards: errors and bookkeeping ---------------------------------------------------------

def test_reward_with_nothing_pending_is_refused():
    """A reward with no pending action raises NoPendingActionError and changes no strength."""
    cs = system()
    cs.add_rule('1###', '0001', 10.0)
    before = cs.state()
    with pytest.raises(NoPendingActionError):
        cs.reinforce(3.0)
    assert cs.state() == before
    cs.act('1000')
    cs.reinforce(3.0)
    after = cs.state()
    with pytest.raises(NoPendingActionError):   # the same action cannot be paid twice
        cs.reinforce(3.0)
    assert cs.state() == after
    assert cs.act('0000') is None               # nothing matched: nothing to reward either
    after = cs.state()
    with pytest.raises(NoPendingActionError):
        cs.reinforce(-1.0)
    assert cs.state() == after


@pytest.mark.parametrize('reward', [math.nan, math.inf, -math.inf, '3', None, True])
def test_non_finite_reward_is_refused(reward):
    """A reward that is not a finite number raises ValueError and keeps the action pending."""
    cs = system()
    cs.add_rule('1###', '0001', 10.0)
    cs.act('1000')
    before = cs.state()
    with pytest.raises(ValueError, match='reward'):
        cs.reinforce(reward)
    assert cs.state() == before and cs.pending
    cs.reinforce(1.0)
    assert not cs.pending


def test_act_without_reward_counts_unrewarded():
    """act() twice without a reward in between counts one 'unrewarded' action."""
    cs = system()
    cs.add_rule('####', '0001', 10.0)
    cs.act('1000')
    assert cs.pending
    cs.act('1000')
    assert cs.counters['unrewarded'] == 1
    cs.reinforce(1.0)
    cs.act('1000')
    assert cs.counters['unrewarded'] == 1


BAD_MESSAGES = ['101', '10101', '', '10a1', '10 1', '1012', '1O10', '\uff11010', 1010, None,
                b'1010', ['1', '0', '1', '0'], 10.0]


@pytest.mark.parametrize('message', BAD_MESSAGES)
def test_bad_message_changes_nothing(message):
    """A bad message raises ValueError from act/match/post, and the whole state is unchanged."""
    cs = ClassifierSystem(4, 4, Params(initial_size=20), seed=3)
    for m in ('1000', '0110', '1111'):
        cs.act(m)
        cs.reinforce(1.0)
    cs.act('0101')          # leave an action pending
    cs.post(['0001'], tag='t')
    before = cs.state()
    with pytest.raises(ValueError, match='message'):
        cs.act(message)
    with pytest.raises(ValueError, match='message'):
        cs.match(message)
    with pytest.raises(ValueError, match='message'):
        cs.post(['0011', message])
    assert cs.state() == before


# --- removal, covering, store size -----------------------------------------------------------

def test_punishment_below_floor_removes_rule():
    """A punishment that takes a rule below strength_floor removes it (the last rule moves in)."""
    cs = system(strength_floor=0.0)
    cs.add_rule('0###', '0001', 10.0)
    cs.add_rule('1###', '0010', 1.0)
    cs.add_rule('11##', '0100', 3.0)
    cs.act('0000')                     # rule 0: 10 - 0.05 - 0.1 - 1.0 = 8.85
    cs.reinforce(-8.0)                 # 0.85 >= 0: kept
    assert cs.size == 3
    assert strengths(cs)[0] == pytest.approx(0.85, rel=1e-9)
    cs.act('0000')                     # 0.85 * (1 - 0.005 - 0.01 - 0.1) = 0.75225
    cs.reinforce(-1.0)                 # -0.24775 < 0: removed
    assert cs.size == 2
    assert [r.condition for r in cs.rules()] == ['11##', '1###']
    assert cs.counters['removed'] == 1
    cs5 = system(strength_floor=5.0)
    cs5.add_rule('0###', '0001', 10.0)
    cs5.act('0000')                    # 8.85
    cs5.reinforce(-3.0)                # 5.85: kept
    assert cs5.size == 1
    cs5.act('0000')                    # 5.85 * 0.885 = 5.17725
    cs5.reinforce(-0.5)                # 4.67725 < 5: removed
    assert cs5.size == 0 and cs5.counters['removed'] == 1


def test_ga_removes_rules_below_floor():
    """When the GA runs it removes every rule below strength_floor."""
    cs = system(strength_floor=5.0, ga_period=1, ga_fraction=0.2, tax_life=0.0, tax_bid=0.0,
                p_mutation=0.0, max_size=50)
    for i in range(8):
        cs.add_rule('1' + format(i, '03b'), '0001', 20.0)
    cs.add_rule('1111', '0010', 1.0)
    cs.add_rule('1110', '0100', 2.0)
    assert cs.act('0000') is None      # no GA before the first cycle
    assert cs.size == 10
    assert cs.act('0000') is None      # GA: 2 offspring, the two weak rules removed
    assert cs.counters['ga_runs'] == 1
    rules = cs.rules()
    assert all(r.strength >= 5.0 for r in rules)
    assert [r for r in rules if r.strength == 20.0] == rules[:8]
    assert not [r for r in rules if r.condition in ('1111', '1110') and r.strength < 5.0]
    assert cs.counters['removed'] >= 2
    assert cs.size == 10 + cs.counters['offspring'] - cs.counters['removed']


def test_covering_creates_a_matching_rule():
    """No match and covering on: a rule with condition == message and initial_strength acts."""
    cs = system(covering=True, cover_p_hash=0.0, initial_strength=7.0)
    cs.add_rule('1###', '0001', 10.0)
    action = cs.act('0110')
    assert cs.size == 2 and cs.counters['covered'] == 1 and cs.counters['no_match'] == 0
    new = cs.rules()[1]
    assert new.condition == '0110'
    assert new.action == action and cs.pending
    assert new.strength == pytest.approx(7.0 - 0.005 * 7.0 - 0.01 * 7.0 - 0.1 * 7.0, rel=REL)
    assert cs.rules()[0].strength == pytest.approx(10.0 - 0.005 * 10.0, rel=REL)
    assert cs.act('0110') == action    # it matches now: no more covering
    assert cs.counters['covered'] == 1


def test_covering_with_hashes_still_matches():
    """cover_p_hash = 1 makes an all-# rule; any cover_p_hash gives a matching condition."""
    cs = system(covering=True, cover_p_hash=1.0)
    cs.act('0110')
    assert cs.rules()[0].condition == '####'
    cs = system(covering=True, cover_p_hash=0.5, condition_bits=12, seed=5)
    gen = np.random.default_rng(11)
    for _ in range(30):
        m = random_message(gen, 12)
        if not len(cs.match(m)):
            cs.act(m)
            rule = cs.rules()[-1]
            assert matches(rule.condition, m)


def test_covering_at_the_widest_action():
    """Covering works for every allowed action width, up to MAX_BITS = 64."""
    for bits in (1, 63, 64):
        cs = system(action_bits=bits, covering=True)
        action = cs.act('0110')
        assert action is not None and re.fullmatch(f'[01]{{{bits}}}', action)
        assert cs.rules()[0].condition == '0110'


def test_covering_off_returns_none_and_counts_no_match():
    """With covering off a message nobody matches gives None, no pending action, no new rule."""
    cs = system(covering=False)
    cs.add_rule('1###', '0001', 10.0)
    assert cs.act('0110') is None
    assert cs.size == 1 and not cs.pending
    assert cs.counters['no_match'] == 1 and cs.counters['cycles'] == 1
    assert strengths(cs) == pytest.approx([10.0 - 0.005 * 10.0], rel=REL)   # life tax still


def test_covering_in_full_store_replaces_weakest():
    """Covering into a full store replaces the weakest rule."""
    cs = system(covering=True, max_size=3)
    cs.add_rule('1###', '0001', 10.0)
    cs.add_rule('11##', '0010', 2.0)
    cs.add_rule('111#', '0100', 6.0)
    cs.act('0000')
    assert cs.size == 3
    assert [r.condition for r in cs.rules()] == ['1###', '0000', '111#']
    assert cs.counters['removed'] == 1 and cs.counters['covered'] == 1


def test_store_size_grows_and_never_exceeds_max_size():
    """Under covering and the GA the store grows from initial_size and stays <= max_size."""
    p = Params(initial_size=5, max_size=40, ga_period=5, covering=True, cover_p_hash=0.1)
    cs = ClassifierSystem(10, 3, p, seed=2)
    gen = np.random.default_rng(7)
    assert cs.size == 5
    sizes = []
    for _ in range(600):
        m = random_message(gen, 10)
        action = cs.act(m)
        sizes.append(cs.size)
        cs.reinforce(1.0 if action[0] == m[0] else -1.0)
        sizes.append(cs.size)
    assert max(sizes) == 40
    assert min(sizes) >= 1
    assert cs.counters['covered'] > 0 and cs.counters['ga_runs'] > 0


# --- GA --------------------------------------------------------------------------------------

def test_ga_invariants_on_random_messages():
    """With the GA every cycle: rules stay well formed, counters add up, size <= max_size."""
    p = Params(initial_size=30, max_size=60, ga_period=1, ga_fraction=0.3, p_mutation=0.1,
               covering=True, cover_p_hash=0.3, ga_niche=False)
    cs = ClassifierSystem(8, 3, p, seed=4)
    gen = np.random.default_rng(8)
    condition, action = re.compile('[01#]{8}'), re.compile('[01]{3}')
    for t in range(400):
        n, runs = cs.size, cs.counters['ga_runs']
        m = random_message(gen, 8)
        a = cs.act(m)
        count = int(round(0.3 * n / 2)) * 2   # offspring per generation, as Params documents
        expect_run = t > 0 and n >= 2 and count >= 2
        assert cs.counters['ga_runs'] == runs + expect_run
        assert action.fullmatch(a)
        cs.reinforce(2.0 if a == m[:3] else -3.0)
        assert cs.size <= 60
        c = cs.counters
        assert cs.size == 30 + c['covered'] + c['offspring'] - c['removed']
    for rule in cs.rules():
        assert condition.fullmatch(rule.condition)
        assert action.fullmatch(rule.action)
        assert rule.specificity == 8 - rule.condition.count('#')
        assert math.isfinite(rule.strength)
        # Below the floor only where removal is left to replacement (punish_removes off).
        assert rule.strength >= p.strength_floor or not p.punish_removes
    assert cs.counters['ga_runs'] > 300 and cs.counters['offspring'] >= cs.counters['ga_runs']


def ga_once(cs, message='0000'):
    """
    Run the GA exactly once (ga_period=1); return the action of the cycle it ran in.

    ``message`` must match no rule of the store, so the first cycle changes no strength (with
    the taxes off); the GA runs before the second cycle's auction.
    """
    assert cs.act(message) is None
    action = cs.act(message)
    assert cs.counters['ga_runs'] == 1
    return action


PARENTS = (('1#01#0', '101'), ('10#1#1', '010'))


def test_crossover_recombines_parents():
    """p_mutation=0, p_crossover=1: each pair of children swaps tails of its two parents."""
    recombined = 0
    for seed in range(20):
        cs = system(condition_bits=6, action_bits=3, seed=seed, ga_period=1, ga_fraction=1.0,
                    p_crossover=1.0, p_mutation=0.0, max_size=2, replacement='weakest',
                    tax_life=0.0, tax_bid=0.0)
        for condition, action in PARENTS:
            cs.add_rule(condition, action, 10.0)
        assert ga_once(cs, '000000') is None
        parents = [c + a for c, a in PARENTS]
        children = [r.condition + r.action for r in cs.rules()]
        assert len(children) == 2
        assert [r.strength for r in cs.rules()] == [5.0, 5.0]   # 0.5 * mean(10, 10)
        options = set()
        for p1 in parents:
            for p2 in parents:
                for cut in range(1, 9):
                    options.add((p1[:cut] + p2[cut:], p2[:cut] + p1[cut:]))
        assert tuple(sorted(children)) in {tuple(sorted(o)) for o in options}
        for position in range(9):   # children are made of the parents' symbols at each position
            assert {c[position] for c in children} <= {p[position] for p in parents}
        if set(children) - set(parents):
            recombined += 1
            assert sorted(c[i] for c in children for i in range(9)) == \
                sorted(p[i] for p in parents for i in range(9))
    assert recombined >= 5


def test_mutation_changes_every_position():
    """p_mutation=1, p_crossover=0: every symbol of every child differs from its parent's."""
    for seed in range(10):
        cs = system(condition_bits=6, action_bits=3, seed=seed, ga_period=1, ga_fraction=1.0,
                    p_crossover=0.0, p_mutation=1.0, max_size=2, replacement='weakest',
                    tax_life=0.0, tax_bid=0.0)
        cs.add_rule('1#01#0', '101', 10.0)
        cs.add_rule('1#01#0', '101', 10.0)
        ga_once(cs, '000000')   # the children may match it: strengths are not checked here
        for rule in cs.rules():
            assert all(a != b for a, b in zip(rule.condition, '1#01#0'))
            assert rule.action == '010'
            assert re.fullmatch('[01#]{6}', rule.condition)


def test_weakest_replacement_replaces_the_weakest():
    """'weakest': in a full store the offspring replace exactly the weakest rules."""
    cs = system(seed=1, ga_period=1, ga_fraction=0.4, p_mutation=0.0, max_size=10,
                replacement='weakest', tax_life=0.0, tax_bid=0.0)
    for i in range(10):
        cs.add_rule('1' + format(i % 8, '03b'), format(i, '04b'), 10.0 + i)
    before = cs.rules()
    assert ga_once(cs) is None
    after = cs.rules()
    assert len(after) == 10
    assert cs.counters['offspring'] == 4 and cs.counters['removed'] == 4
    kept = [r for r in after if r in before]
    assert sorted(kept) == sorted(before[4:])               # strengths 14 .. 19 survive
    assert [after[i] for i in range(4, 10)] == before[4:]   # in place
    for child in after[:4]:
        assert child not in before
        assert 0.5 * 10.0 <= child.strength <= 0.5 * 19.0


def test_crowding_replaces_only_weak_candidates():
    """'crowding': victims are the weakest of their subpopulations, most similar to the child."""
    for seed in range(10):
        cs = system(seed=seed, ga_period=1, ga_fraction=0.2, p_mutation=0.0, max_size=10,
                    replacement='crowding', crowding_factor=20, crowding_subpop=60,
                    tax_life=0.0, tax_bid=0.0)
        for i in range(8):
            cs.add_rule('1111', format(i, '04b'), 100.0)
        cs.add_rule('1111', '1111', 0.5)    # weak, identical condition to the offspring
        cs.add_rule('0000', '1111', 0.5)    # weak, every position differs
        before = cs.rules()
        assert ga_once(cs, '0101') is None
        after = cs.rules()
        assert after[:8] == before[:8]      # strong rules are never candidates here
        assert after[9] == before[9]        # the dissimilar weak rule is spared
        assert after[8] != before[8]        # the similar weak rule is replaced
        # 0.5 * min(mean of the parents' strengths (100), initial_strength (10)): an untried rule
        assert after[8].strength == pytest.approx(5.0, rel=REL)
        assert cs.counters['offspring'] == 1 and cs.counters['removed'] == 1


def test_ga_offspring_counter_matches_store_when_store_nearly_full():
    """
    Offspring placed in the last free slots are not overwritten by their own siblings.

    A store of 10 equal rules with room for one more: a generation of 2 offspring should leave
    2 offspring in the store (one added, one replacing an old rule), as counters['offspring']
    says.
    """
    cs = system(seed=1, ga_period=1, ga_fraction=0.2, p_mutation=0.0, max_size=11,
                replacement='weakest', tax_life=0.0, tax_bid=0.0)
    for i in range(10):
        cs.add_rule('1' + format(i % 8, '03b'), format(i, '04b'), 10.0)
    assert ga_once(cs) is None
    children = [r for r in cs.rules() if r.strength == 5.0]   # 0.5 * mean(10, 10)
    assert cs.counters['offspring'] == 2
    assert len(children) == cs.counters['offspring']
    assert sum(r.strength == 10.0 for r in cs.rules()) == 9


# --- message list ----------------------------------------------------------------------------

def test_message_list_fifo_and_tags():
    """Messages come out oldest first, each with the tag it was posted with."""
    ml = MessageList(4, 4)
    ml.post(['0001', '0010'], tag='a')
    ml.post(['0100'], tag=7)
    assert len(ml) == 3
    assert list(ml) == [('0001', 'a'), ('0010', 'a'), ('0100', 7)]
    assert ml.pop() == ('0001', 'a')
    ml.post(['1000'])
    assert [ml.pop() for _ in range(4)] == [('0010', 'a'), ('0100', 7), ('1000', None), None]


def test_message_list_post_is_all_or_none():
    """A bad message or an overflow rejects the whole post."""
    ml = MessageList(3, 4)
    ml.post(['0001'], tag='a')
    with pytest.raises(ValueError, match='message'):
        ml.post(['0010', '01x0'], tag='b')
    assert list(ml) == [('0001', 'a')]
    with pytest.raises(ValueError, match='full'):
        ml.post(['0010', '0100', '1000'], tag='c')
    assert list(ml) == [('0001', 'a')]
    ml.post(['0010', '0100'], tag='d')
    assert len(ml) == 3
    with pytest.raises(ValueError, match='capacity of 3'):
        ml.post(['1111'])
    assert len(ml) == 3


def test_step_serves_one_message_per_call():
    """step() acts on the oldest queued message and returns Cycle(message, action, tag)."""
    cs = system(action_bits=2, message_list_size=3)
    cs.add_rule('0###', '01', 10.0)
    cs.add_rule('1###', '10', 10.0)
    assert cs.step() is None
    cs.post(['0001', '1000'], tag='x')
    cs.post(['0110'], tag='y')
    with pytest.raises(ValueError, match='full'):
        cs.post(['1111'])
    first = cs.step()
    assert isinstance(first, Cycle)
    assert first == Cycle('0001', '01', 'x')
    assert cs.counters['cycles'] == 1 and len(cs.messages) == 2 and cs.pending
    cs.reinforce(1.0)
    assert cs.step() == Cycle('1000', '10', 'x')
    assert cs.step() == Cycle('0110', '01', 'y')
    assert cs.step() is None
    assert cs.counters['cycles'] == 3 and cs.counters['unrewarded'] == 1


# --- save and load ---------------------------------------------------------------------------

def trained(seed=5, cycles=300, **values):
    """Return a system with learned rules, a pending action and queued messages."""
    cs = ClassifierSystem(4, 4, Params(initial_size=30, ga_period=50, **values), seed=seed)
    gen = np.random.default_rng(seed + 100)
    for _ in range(cycles):
        m = DIRECTIONS[int(gen.integers(9))]
        cs.reinforce(3.0 if cs.act(m) == m else -20.0)
    cs.act('1100')
    cs.post(['0001', '1001'], tag='queued')
    return cs


def drive(cs, cycles, seed):
    """Run ``cycles`` cycles on seeded messages; return the actions and the final strengths."""
    gen = np.random.default_rng(seed)
    actions = []
    for _ in range(cycles):
        if cs.pending:
            cs.reinforce(3.0)
        m = DIRECTIONS[int(gen.integers(9))]
        actions.append(cs.act(m))
        cs.reinforce(3.0 if actions[-1] == m else -20.0)
    return actions, strengths(cs)


def test_save_load_round_trip_is_exact(tmp_path):
    """load(save()) restores state() exactly, and both systems then run identically."""
    a = trained()
    path = tmp_path / 'store.json'
    a.save(path)
    b = ClassifierSystem(4, 4, a.params, seed=999)
    assert b.state() != a.state()
    b.load(path)
    assert b.state() == a.state()
    assert b.step() == a.step()
    assert drive(a, 200, 1) == drive(b, 200, 1)
    assert a.state() == b.state()


def test_a_store_saved_after_a_reward_that_removed_rules_loads(tmp_path):
    """
    A reward removes the punished general rules: the store saved then loads, and runs the same.

    The rewarded and punished sets of the cycle once stayed after its reward, pointing past the
    shrunk store, so such a file was refused and a restarted node lost its rules. Files of that
    kind (nothing pending, stale sets) load too: with nothing pending the sets are not read.
    """
    a = ClassifierSystem(4, 4, Params(initial_size=0, ga_period=0), seed=3)
    for condition in ('####', '1###', '10##', '1#0#'):
        a.add_rule(condition, '0001', 10.0)  # general rules of another action: punished
    a.add_rule('1000', '1000', 30.0)
    assert a.act('1000') == '1000'
    a.reinforce(3.0)
    assert a.size == 1 + 15  # the four general rules removed; the 15 covered ones stay
    path = tmp_path / 'store.json'
    a.save(path)
    b = ClassifierSystem(4, 4, a.params, seed=4)
    b.load(path)
    assert b.state() == a.state()
    assert drive(a, 100, 5) == drive(b, 100, 5)
    old = json.loads(path.read_text())
    old.update(pending=None, pending_set=[40, 41], pending_others=[42])  # an earlier version's
    path.write_text(json.dumps(old))
    c = ClassifierSystem(4, 4, a.params, seed=4)
    c.load(path)
    assert c.size == len(old['rules']) and c.rules() == ClassifierSystem.from_file(path).rules()


def test_the_pending_winner_is_the_rule_that_won():
    """pending_winner: the winner as it is while its reward is awaited; None after the reward."""
    cs = ClassifierSystem(4, 4, Params(initial_size=0, ga_period=0, sigma_bid=0.0), seed=1)
    cs.add_rule('1###', '1000', 30.0)
    cs.add_rule('10##', '0100', 10.0)
    assert cs.pending_winner is None
    assert cs.act('1000') == '1000'
    winner = cs.pending_winner
    assert (winner.condition, winner.action, winner.specificity) == ('1###', '1000', 1)
    assert winner.rewarded == winner.punished == 0 and not cs.winner_is_offspring
    cs.reinforce(3.0)
    assert cs.pending_winner is None


def test_from_file_builds_the_saved_system(tmp_path):
    """from_file restores the file's params and state; explicit params override the file's."""
    a = trained(c_bid=0.12)
    path = tmp_path / 'store.json'
    a.save(str(path))
    b = ClassifierSystem.from_file(path)
    assert b.params == a.params and b.state() == a.state()
    assert drive(a, 50, 2) == drive(b, 50, 2)
    c = ClassifierSystem.from_file(path, Params(c_bid=0.2, initial_size=0))
    assert c.params.c_bid == 0.2
    assert c.rules() == ClassifierSystem.from_file(path).rules()


def corrupt(path, edit):
    """Rewrite the JSON store at ``path`` with ``edit(data)`` applied."""
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


CORRUPTIONS = {
    'wrong format': (lambda d: d.update(format='rmlgs_ros.classifier_system/0'), 'format'),
    'no format': (lambda d: d.pop('format'), 'format'),
    'condition bits': (lambda d: d.update(condition_bits=5), 'condition_bits'),
    'action bits': (lambda d: d.update(action_bits=3), 'action_bits'),
    'bad condition symbol': (lambda d: d['rules'][0].__setitem__(0, '1x##'), 'rule 0'),
    'short condition': (lambda d: d['rules'][1].__setitem__(0, '1##'), 'rule 1'),
    'bad action symbol': (lambda d: d['rules'][2].__setitem__(1, '01#0'), 'rule 2'),
    'nan strength': (lambda d: d['rules'][0].__setitem__(2, math.nan), 'strength'),
    'string strength': (lambda d: d['rules'][0].__setitem__(2, '3.0'), 'strength'),
    'rule not a triple': (lambda d: d['rules'].__setitem__(0, ['####', '0000']), 'rule 0'),
    'rules missing': (lambda d: d.pop('rules'), 'rules'),
    'too many rules': (lambda d: d.update(rules=d['rules'] * 1001), 'max_size'),
    'counters': (lambda d: d['counters'].pop('cycles'), 'counters'),
    'negative counter': (lambda d: d['counters'].update(cycles=-1), 'counters'),
    'pending out of range': (lambda d: d.update(pending=10 ** 6), 'pending'),
    'pending a boolean': (lambda d: d.update(pending=True), 'pending'),
    'counter a boolean': (lambda d: d['counters'].update(cycles=True), 'counters'),
    'bad message': (lambda d: d.update(messages=[['01x1', None]]), 'messages'),
    'rng': (lambda d: d.update(rng={'bit_generator': 'PCG64'}), 'rng'),
    'only a format': (lambda d: (d.clear(), d.update(format=None)), 'format'),
}


@pytest.mark.parametrize('case', sorted(CORRUPTIONS))
def test_load_rejects_bad_store_and_changes_nothing(tmp_path, case):
    """A corrupt store raises ValueError naming the file and the fault; the system is unchanged."""
    edit, what = CORRUPTIONS[case]
    path = tmp_path / 'store.json'
    trained(seed=8).save(path)
    corrupt(path, edit)
    cs = trained(seed=9)
    before = cs.state()
    with pytest.raises(ValueError, match=re.escape(str(path)) + '.*' + re.escape(what)):
        cs.load(path)
    assert cs.state() == before
    with pytest.raises(ValueError):
        ClassifierSystem.from_file(path)


@pytest.mark.parametrize('content', ['{not json', '', '[1, 2', '\xff\xfe', 'null', '[]'])
def test_load_rejects_corrupt_json(tmp_path, content):
    """Corrupt JSON or JSON of the wrong shape raises ValueError; nothing changes."""
    path = tmp_path / 'store.json'
    path.write_text(content, encoding='latin-1')
    cs = trained(seed=3, cycles=50)
    before = cs.state()
    with pytest.raises(ValueError, match=re.escape(str(path))):
        cs.load(path)
    assert cs.state() == before
    with pytest.raises(ValueError, match=re.escape(str(path))):
        ClassifierSystem.from_file(path)


def test_load_rejects_truncated_and_missing_files(tmp_path):
    """A truncated file or a missing one raises ValueError; nothing changes."""
    path = tmp_path / 'store.json'
    trained(seed=4, cycles=50).save(path)
    text = path.read_text()
    cs = trained(seed=6, cycles=50)
    before = cs.state()
    for cut in (1, len(text) // 3, len(text) // 2, len(text) - 2):
        path.write_text(text[:cut])
        with pytest.raises(ValueError, match='cannot read a rule store'):
            cs.load(path)
        assert cs.state() == before
    with pytest.raises(ValueError, match='cannot read a rule store'):
        cs.load(tmp_path / 'missing.json')
    with pytest.raises(ValueError, match='cannot read a rule store'):
        ClassifierSystem.from_file(tmp_path / 'missing.json')
    assert cs.state() == before


def test_load_rejects_out_of_range_rng_state_with_value_error(tmp_path):
    """An RNG state integer out of range (a corrupt file) is a ValueError like any other fault."""
    path = tmp_path / 'store.json'
    trained(seed=4, cycles=20).save(path)
    corrupt(path, lambda d: d['rng']['state'].update(state=-1))
    cs = trained(seed=6, cycles=20)
    before = cs.state()
    with pytest.raises(ValueError, match='rng'):
        cs.load(path)
    assert cs.state() == before


def test_save_is_atomic(tmp_path, monkeypatch):
    """Saving leaves no temporary file, replaces an existing file, and a failed save keeps it."""
    path = tmp_path / 'store.json'
    path.write_text('old contents')
    cs = trained(seed=2, cycles=50)
    cs.save(path)
    assert os.listdir(tmp_path) == ['store.json']
    assert json.loads(path.read_text()) == json.loads(json.dumps(cs.state()))
    good = path.read_text()
    cs.post(['0000'], tag=object())   # not JSON-serialisable: the save must fail
    with pytest.raises(TypeError):
        cs.save(path)
    assert path.read_text() == good
    assert os.listdir(tmp_path) == ['store.json']
    monkeypatch.chdir(tmp_path)       # a bare file name saves into the current directory
    trained(seed=2, cycles=10).save('bare.json')
    assert sorted(os.listdir(tmp_path)) == ['bare.json', 'store.json']


def test_a_binary_save_loads_exactly_and_runs_the_same(tmp_path):
    """save(binary=True): an .npz archive that load and from_file restore as a JSON save does."""
    a = trained()
    path = tmp_path / 'store.json'
    a.save(path, {'node': 7}, binary=True)
    assert path.read_bytes()[:4] == b'PK\x03\x04'
    b = ClassifierSystem(4, 4, a.params, seed=999)
    assert b.load(path) == {'node': 7}
    assert b.state() == a.state()
    c = ClassifierSystem.from_file(path)
    assert c.params == a.params and c.state() == a.state()
    assert drive(a, 200, 1) == drive(b, 200, 1) == drive(c, 200, 1)
    assert a.state() == b.state() == c.state()
    empty = ClassifierSystem(4, 4, Params(initial_size=0), seed=1)
    empty.save(path, binary=True)
    assert ClassifierSystem.from_file(path).state() == empty.state()


def rewrite_archive(path, **changes):
    """Rewrite the binary store at ``path`` with its arrays changed (None: left out)."""
    with np.load(path) as archive:
        arrays = {name: archive[name] for name in archive.files}
    arrays.update(changes)
    np.savez(path, **{k: v for k, v in arrays.items() if v is not None})


def test_a_damaged_binary_store_is_refused_and_changes_nothing(tmp_path):
    """Cut, garbled or holding arrays that are no store: ValueError naming the file."""
    path = tmp_path / 'store.npz'
    good = trained(seed=4, cycles=50)
    good.save(path, binary=True)
    raw = path.read_bytes()
    n = good.size
    cs = trained(seed=6, cycles=50)
    before = cs.state()
    damages = [raw[:cut] for cut in (4, len(raw) // 3, len(raw) // 2, len(raw) - 2)]
    damages.append(raw[:len(raw) // 2] + bytes(64) + raw[len(raw) // 2 + 64:])
    for damaged in damages:
        path.write_bytes(damaged)
        with pytest.raises(ValueError, match=re.escape(str(path)) + '.*cannot read'):
            cs.load(path)
        assert cs.state() == before
    for changes, what in (({'json': None}, 'json'), ({'care': None}, 'columns'),
                          ({'action': np.full(n, 16, np.uint64)}, 'action_bits'),
                          ({'care': np.full(n, 16, np.uint64)}, 'condition_bits'),
                          ({'strength': np.full(n, np.nan)}, 'finite'),
                          ({'punished': np.full(n, -1)}, 'negative'),
                          ({'rewarded': np.zeros(n + 1, np.int64)}, 'lengths'),
                          ({'strength': np.zeros((n, 1))}, 'lengths'),
                          ({'strength': np.array(['x'] * n)}, 'columns')):
        good.save(path, binary=True)
        rewrite_archive(path, **changes)
        with pytest.raises(ValueError, match=re.escape(str(path)) + '.*' + what):
            cs.load(path)
        assert cs.state() == before
        with pytest.raises(ValueError, match=re.escape(str(path))):
            ClassifierSystem.from_file(path)


def test_json_nested_too_deeply_is_one_line_and_changes_nothing(tmp_path):
    """A store of '[' * 200000 is one ValueError line naming the file, not a RecursionError."""
    path = tmp_path / 'deep.json'
    path.write_text('[' * 200000)
    cs = trained(seed=3, cycles=50)
    before = cs.state()
    for read in (cs.load, ClassifierSystem.from_file):
        with pytest.raises(ValueError) as error:
            read(path)
        assert str(error.value) == f'{path}: cannot read a rule store: JSON nested too deeply ' \
            'to read'
    assert cs.state() == before


# --- determinism and learning ----------------------------------------------------------------

def run_seeded(seed, cycles=500):
    """Run a default system for ``cycles`` cycles on messages from a fixed generator."""
    cs = ClassifierSystem(6, 3, Params(ga_period=100), seed=seed)
    gen = np.random.default_rng(12345)
    actions = []
    for _ in range(cycles):
        m = random_message(gen, 6)
        actions.append(cs.act(m))
        cs.reinforce(3.0 if actions[-1] == m[:3] else -20.0)
    return actions, cs.rules(), cs.counters


def test_same_seed_same_run_different_seed_differs():
    """The same seed gives identical rules and actions over 500 cycles; another seed differs."""
    a, b, c = run_seeded(17), run_seeded(17), run_seeded(18)
    assert a == b
    assert a[2]['ga_runs'] == 500 // 100  # the niche GA, every ga_period cycles
    assert a[1] != c[1] and a[0] != c[0]


def learn_directions(seed, steps=2000, block=50):
    """
    Train a default system on 'direction -> same move'; return it and its first perfect step.

    Rewards are +3 for a correct action (action == message) and -20 for a wrong one; the block
    is perfect when all of its 50 responses were correct (blocks end at multiples of 50).
    """
    cs = ClassifierSystem(4, 4, Params(), seed=seed)
    gen = np.random.default_rng([seed, 2024])
    correct, first_perfect = 0, None
    for step in range(1, steps + 1):
        m = DIRECTIONS[int(gen.integers(len(DIRECTIONS)))]
        ok = cs.act(m) == m
        cs.reinforce(3.0 if ok else -20.0)
        correct += ok
        if step % block == 0:
            if correct == block and first_perfect is None:
                first_perfect = step
            correct = 0
    return cs, first_perfect


@pytest.fixture(scope='module')
def learned():
    """Systems trained on the direction task, seeds 0-9."""
    return [learn_directions(seed) for seed in range(10)]


def test_engine_learns_direction_mapping(learned):
    """A perfect block of 50 within 2,000 steps in at least 9 of 10 seeds."""
    firsts = [first for _, first in learned]
    assert sum(first is not None for first in firsts) >= 9, firsts


def test_strongest_matching_rule_is_right_after_learning(learned):
    """After learning, the highest-bid matching rule for each of the 9 messages is right."""
    good = 0
    for cs, _ in learned:
        rules = {m: best_rule(cs, m) for m in DIRECTIONS}
        good += all(r is not None and r.action == m for m, r in rules.items())
    assert good >= 9


def test_counters_after_learning_are_consistent(learned):
    """Every cycle got exactly one reward or punishment; the store size adds up."""
    for cs, _ in learned:
        c = cs.counters
        assert c['cycles'] == 2000 == c['rewards'] + c['punishments']
        assert c['unrewarded'] == 0 and c['no_match'] == 0
        assert cs.size == 50 + c['covered'] + c['offspring'] - c['removed'] <= cs.params.max_size
        assert collections.Counter(len(r.condition) for r in cs.rules()) == {4: cs.size}


# --- the learning mechanisms added to the paper's (exact numbers on hand-built stores) ----------

def learning(**values):
    """Return a hand-built system with the added learning mechanisms on (as in ``panmictic``)."""
    on = {name: PRESETS['panmictic'].get(name, getattr(Params(), name)) for name in BASE}
    return system(**{**on, **values})


def test_bid_noise_can_make_a_lower_bid_win_exactly():
    """EB = B + N(0, sigma_bid): the highest effective bid wins; noise is drawn per bidder."""
    sigma, wins = 0.075, collections.Counter()
    for seed in range(200):
        cs = system(sigma_bid=sigma, seed=seed)
        cs.add_rule('1###', '0001', 10.0)   # B = 1.0
        cs.add_rule('#0##', '0010', 9.5)    # B = 0.95
        noise = np.random.default_rng(seed).normal(0.0, sigma, 2)
        expected = '0001' if 1.0 + noise[0] >= 0.95 + noise[1] else '0010'
        action = cs.act('1000')
        assert action == expected
        wins[action] += 1
    # P(the lower bid wins) = P(N(0, 2 sigma^2) > 0.05) = 0.32: both must win sometimes.
    assert 40 <= wins['0010'] <= 90, wins
    for seed in range(20):              # without noise the higher bid always wins
        cs = system(sigma_bid=0.0, seed=seed)
        cs.add_rule('1###', '0001', 10.0)
        cs.add_rule('#0##', '0010', 9.5)
        assert cs.act('1000') == '0001'


def test_specificity_ranks_but_equation_1_is_paid():
    """pay_specificity off: the auction ranks c_bid (bid1 + bid2 spec) S, winners pay c_bid S."""
    cs = learning(bid2=0.5, tax_life=0.0, tax_bid=0.0, others_punishment=0.0)
    cs.add_rule('1###', '0001', 12.0)   # ranks 0.1 * 1.5 * 12 = 1.8
    cs.add_rule('1000', '0010', 7.0)    # ranks 0.1 * 3.0 * 7 = 2.1: wins
    assert cs.act('1000') == '0010'
    assert strengths(cs) == pytest.approx([12.0, 7.0 - 0.7], rel=REL)


def test_action_set_pays_and_shares_the_reward():
    """Every matching rule with the winner's action pays its bid and gets the reward."""
    cs = learning(tax_life=0.0, tax_bid=0.0, others_punishment=0.0,
                  remove_punished_general=False)
    cs.add_rule('1###', '0001', 10.0)   # wins (ranks 0.1 * 1.25 * 10 = 1.25)
    cs.add_rule('10##', '0001', 4.0)    # same action: in the action set
    cs.add_rule('1#0#', '0010', 6.0)    # another action: untouched (others_punishment 0)
    cs.add_rule('0###', '0001', 50.0)   # does not match
    assert cs.act('1000') == '0001'
    assert strengths(cs) == pytest.approx([9.0, 3.6, 6.0, 50.0], rel=REL)
    cs.reinforce(3.0)
    assert strengths(cs) == pytest.approx([12.0, 6.6, 6.0, 50.0], rel=REL)
    assert [(r.rewarded, r.punished) for r in cs.rules()] == [(1, 0), (1, 0), (0, 0), (0, 0)]
    assert cs.act('1000') == '0001'
    cs.reinforce(-20.0)                 # a punishment goes to the whole action set too
    assert strengths(cs) == pytest.approx([12.0 - 1.2 - 20.0, 6.6 - 0.66 - 20.0, 6.0, 50.0],
                                          rel=REL)
    assert [(r.rewarded, r.punished) for r in cs.rules()][:2] == [(1, 1), (1, 1)]
    assert cs.size == 4                 # punished, not removed (punish_removes off)
    alone = learning(tax_life=0.0, tax_bid=0.0, action_set=False)
    alone.add_rule('1###', '0001', 10.0)
    alone.add_rule('10##', '0001', 4.0)
    alone.act('1000')
    alone.reinforce(3.0)
    assert strengths(alone) == pytest.approx([12.0, 4.0], rel=REL)


def test_the_others_are_punished_when_the_winner_is_rewarded():
    """A reward for the winner classifiers and punishment (pay the bid, lose 20) for the others."""
    cs = learning(tax_life=0.0, tax_bid=0.0, others_punishment=20.0,
                  remove_punished_general=False)
    cs.add_rule('1###', '0001', 10.0)   # wins
    cs.add_rule('1#0#', '0010', 6.0)    # another action
    assert cs.act('1000') == '0001'
    cs.reinforce(3.0)
    assert strengths(cs) == pytest.approx([12.0, 6.0 - 0.6 - 20.0], rel=REL)
    assert cs.rules()[1].punished == 1
    cs.act('1000')                      # rule 0 wins again and is punished: others untouched
    cs.reinforce(-20.0)
    assert strengths(cs) == pytest.approx([12.0 - 1.2 - 20.0, -14.6], rel=REL)
    assert cs.counters['punishments'] == 1


def test_covering_makes_every_missing_action_specific():
    """Covering adds a specific rule for each action no specific matching rule advocates."""
    cs = learning(covering=True, condition_bits=3, action_bits=2, initial_strength=10.0)
    cs.add_rule('###', '01', 30.0)      # general: does not count as covering action 01
    cs.add_rule('110', '10', -5.0)      # specific and punished: action 10 is not missing
    cs.act('110')
    made = sorted((r.condition, r.action) for r in cs.rules()[2:])
    assert made == [('110', '00'), ('110', '01'), ('110', '11')]
    assert all(r.strength < 10.0 for r in cs.rules()[2:])   # they bid (bid tax) and one won
    assert cs.counters['covered'] == 3
    cs.act('110')
    assert cs.counters['covered'] == 3 and cs.size == 5


def test_an_untried_action_outbids_a_punished_one():
    """After a punishment the next try on that message is a different, untried action."""
    cs = learning(covering=True, condition_bits=2, action_bits=2, sigma_bid=0.075, seed=4)
    tried = []
    for _ in range(4):
        tried.append(cs.act('10'))
        cs.reinforce(-20.0)
    assert sorted(tried) == ['00', '01', '10', '11']


def test_replacement_spares_experienced_rules():
    """Covering into a full store replaces the weakest untried rule or punished general one."""
    cs = learning(covering=True, max_size=4, tax_life=0.0, tax_bid=0.0, action_bits=1,
                  others_punishment=0.0)
    cs.add_rule('0000', '0', 10.0)
    cs.act('0000')                      # rule 1 ('0000' -> 1) covered; one of them wins
    cs.reinforce(-20.0)                 # the winner: tried, specific, punished: spared
    cs.add_rule('11##', '1', -3.0)      # untried general, weakest: replaced first
    cs.add_rule('1###', '0', 2.0)
    assert cs.size == 4
    cs.act('0101')                      # covers 0101 -> 0 and 0101 -> 1 into a full store
    conditions = sorted(r.condition for r in cs.rules())
    assert conditions == ['0000', '0000', '0101', '0101']
    assert cs.counters['removed'] == 2


def test_ga_spares_proven_rules_and_drops_copies():
    """Offspring never replace a rewarded, never punished rule, and copies of rules are dropped."""
    cs = learning(ga_period=1, ga_fraction=1.0, p_mutation=0.0, p_crossover=0.0, max_size=2,
                  replacement='weakest', tax_life=0.0, tax_bid=0.0)
    cs.add_rule('1111', '0001', 10.0)
    cs.add_rule('0000', '0010', 10.0)
    cs.act('1111')
    cs.reinforce(3.0)
    before = cs.rules()
    cs.act('1111')                      # GA: both offspring copy a parent: dropped
    assert cs.counters['ga_runs'] == 1 and cs.counters['offspring'] == 0
    assert [r[:2] for r in cs.rules()] == [r[:2] for r in before]
    mutant = learning(ga_period=1, ga_fraction=1.0, p_mutation=1.0, p_crossover=0.0,
                      max_size=2, replacement='weakest', tax_life=0.0, tax_bid=0.0)
    mutant.add_rule('1111', '0001', 10.0)
    mutant.add_rule('0000', '0010', 10.0)
    mutant.act('1111')
    mutant.reinforce(3.0)               # rule 0 is proven
    mutant.act('1111')                  # GA: 2 new offspring, only rule 1 can be replaced
    rules = mutant.rules()
    assert rules[0][:2] == ('1111', '0001') and rules[0].rewarded == 1
    assert rules[1][:2] != ('0000', '0010')
    assert mutant.counters['offspring'] == 1


def test_experience_round_trips_through_save(tmp_path):
    """The rewarded / punished counts and the pending action set survive save and load."""
    cs = learning(covering=True)
    cs.act('1010')
    cs.reinforce(3.0)
    cs.act('1010')
    path = tmp_path / 'store.json'
    cs.save(path)
    copy = ClassifierSystem(4, 4, cs.params, seed=99)
    copy.load(path)
    assert copy.rules() == cs.rules()
    assert copy.state() == cs.state()
    cs.reinforce(-20.0)
    copy.reinforce(-20.0)
    assert copy.rules() == cs.rules()


def test_a_punished_general_rule_is_removed_a_specific_one_stays():
    """remove_punished_general: a punished general rule (winner or other) goes; specific stay."""
    cs = learning(tax_life=0.0, tax_bid=0.0, others_punishment=20.0)
    cs.add_rule('1###', '0001', 10.0)   # general, wins
    cs.add_rule('1000', '0001', 9.0)    # specific, same action
    cs.add_rule('10##', '0010', 8.0)    # general, another action
    cs.add_rule('1000', '0100', 7.0)    # specific, another action
    assert cs.act('1000') == '0001'
    cs.reinforce(3.0)                   # the others are punished: the general one is removed
    assert [(r.condition, r.action) for r in cs.rules()] == [
        ('1###', '0001'), ('1000', '0001'), ('1000', '0100')]
    assert strengths(cs) == pytest.approx([12.0, 11.1, 7.0 - 0.7 - 20.0], rel=REL)
    assert cs.act('1000') == '0001'
    cs.reinforce(-20.0)                 # the winners are punished: the general one is removed
    assert [(r.condition, r.action) for r in cs.rules()] == [('1000', '0100'), ('1000', '0001')]
    assert cs.counters['removed'] == 2


def test_general_rules_the_specific_record_shows_wrong_are_removed_before_the_auction():
    """remove_known_wrong: the message's tried specific rules say which actions are wrong."""
    cs = learning(tax_life=0.0, tax_bid=0.0, others_punishment=0.0,
                  remove_punished_general=False, remove_known_wrong=True)
    cs.add_rule('1000', '0100', 10.0)   # specific: will be punished
    cs.add_rule('1000', '1000', 9.0)    # specific: will be rewarded
    assert cs.act('1000') == '0100'
    cs.reinforce(-20.0)                 # 0100 is wrong on 1000
    assert cs.act('1000') == '1000'
    cs.reinforce(3.0)                   # 1000 is right on 1000
    cs.add_rule('1###', '0100', 50.0)   # general, known wrong here (punished specific)
    cs.add_rule('#000', '0001', 40.0)   # general, another action than the right one
    cs.add_rule('10##', '1000', 30.0)   # general, the right action: stays
    cs.add_rule('0###', '0001', 60.0)   # does not match: stays
    before = cs.counters['removed']
    assert cs.act('1000') == '1000'     # the strong wrong general rules never bid
    assert cs.counters['removed'] == before + 2
    assert sorted((r.condition, r.action) for r in cs.rules()) == [
        ('0###', '0001'), ('10##', '1000'), ('1000', '0100'), ('1000', '1000')]


def test_known_wrong_needs_an_unambiguous_record_and_can_be_off():
    """A specific rule both rewarded and punished proves nothing; the switch off keeps all."""
    def store(**values):
        cs = learning(tax_life=0.0, tax_bid=0.0, others_punishment=0.0,
                      remove_punished_general=False, **values)
        cs.add_rule('1000', '1000', 10.0)
        assert cs.act('1000') == '1000'
        cs.reinforce(3.0)
        return cs
    cs = store(remove_known_wrong=True)
    assert cs.act('1000') == '1000'
    cs.reinforce(-20.0)                 # now rewarded once and punished once: ambiguous
    cs.add_rule('1###', '0001', 50.0)
    assert cs.act('1000') == '0001'
    assert cs.size == 2
    off = store(remove_known_wrong=False)
    off.add_rule('1###', '0001', 50.0)
    assert off.act('1000') == '0001'
    assert off.size == 2


class Uncached(ClassifierSystem):
    """The same system, matching every message anew and checking every general rule each time."""

    def _matching(self, bits):
        self._matches = {}
        return super()._matching(bits)


@pytest.mark.parametrize('seed', range(3))
@pytest.mark.parametrize('values', [{}, {'remove_punished_general': False},
                                    {'remove_punished_general': False, 'action_set': False,
                                     'others_punishment': 0.0},
                                    {'punish_removes': True, 'strength_floor': 5.0}])
@pytest.mark.parametrize('task', ['direction', 'copy the first bit'])
def test_the_kept_match_sets_change_nothing(tmp_path, seed, values, task):
    """
    Kept match sets and known-wrong checks change nothing: the run is that of a system without.

    A message's match set is kept until the store changes, and a message with no general rule
    known wrong is not checked again until a rule is first rewarded or punished. The run is
    exactly that of a system that matches and checks anew every cycle (covering, the GA,
    removals, replacement, rules added by hand and a load included).
    """
    gen = np.random.default_rng(seed)
    if task == 'direction':  # LCS-1's: 16 messages, 16 actions, nothing general is right
        bits, messages, right = (4, 4), [random_message(gen, 4) for _ in range(16)], move_correct
    else:  # LCS-C's: general rules are right; 6 messages, so the store is soon left unchanged
        bits, messages = (5, 1), [random_message(gen, 5) for _ in range(6)]

        def right(message, action):
            return action == message[0]
    params = Params(max_size=60, ga_period=40, initial_size=30, **values)
    kept, anew = ClassifierSystem(*bits, params, seed=seed), Uncached(*bits, params, seed=seed)
    for i in range(800):
        message = messages[gen.integers(len(messages))]
        found = kept.match(message)
        kept.match(message)[:] = 0  # match() gives a copy: the kept set is not changed
        assert kept.match(message).tolist() == found.tolist()
        actions = {kept.act(message), anew.act(message)}
        assert len(actions) == 1
        action = actions.pop()
        if action is not None:
            reward = 3.0 if right(message, action) else -20.0
            kept.reinforce(reward)
            anew.reinforce(reward)
        if i % 50 == 0:
            rule = (random_message(gen, bits[0]).replace('1', '#'),
                    random_message(gen, bits[1]))
            kept.add_rule(*rule)
            anew.add_rule(*rule)
        if i % 97 == 0:
            kept.save(tmp_path / 'store.json')
            kept.load(tmp_path / 'store.json')
        assert kept.state() == anew.state()


# --- the niche GA, subsumption, general covering and the presets -------------------------------

def niche(**values):
    """Return a hand-built system with the niche GA every cycle and nothing else random."""
    return system(**{'ga_niche': True, 'ga_period': 1, 'action_set': True,
                     'offspring_strength': 1.0, 'ga_drop_copies': True, **values})


def test_the_niche_ga_breeds_in_the_action_set_offspring_that_match_the_message():
    """Parents come from the reinforced action set; mutation keeps the message matched."""
    cs = niche(condition_bits=6, action_bits=3, p_mutation=0.5, p_crossover=1.0,
               ga_drop_copies=True, max_size=50)
    cs.add_rule('1#0#1#', '101', 10.0)
    cs.add_rule('##0##0', '101', 10.0)
    cs.add_rule('110##0', '011', 10.0)   # matches, another action: not a parent
    cs.add_rule('0#####', '101', 10.0)   # does not match: not a parent
    for _ in range(20):
        assert cs.act('110010') == '101'
        cs.reinforce(3.0)
    children = cs.rules()[4:]
    assert cs.counters['ga_runs'] == 20 and cs.counters['offspring'] == len(children) > 0
    for rule in children:
        assert rule.action == '101' and matches(rule.condition, '110010')
        assert rule.strength == pytest.approx(cs.params.initial_strength, rel=0.1) \
            or rule.rewarded > 0
    assert cs.rules()[3][:2] == ('0#####', '101') and cs.rules()[2][:2] == ('110##0', '011')


def test_the_niche_ga_runs_every_ga_period_cycles_and_not_at_all_with_0():
    """ga_period counts cycles between niche GA runs; 0 turns the GA off."""
    for period, runs in ((1, 12), (4, 3), (0, 0)):
        cs = niche(ga_period=period, p_mutation=0.3)
        cs.add_rule('1###', '1000', 10.0)
        for _ in range(12):
            cs.act('1000')
            cs.reinforce(3.0)
        assert cs.counters['ga_runs'] == runs, period


def test_an_offspring_an_experienced_right_parent_covers_is_dropped():
    """GA subsumption: a child more specific than an experienced, never punished parent."""
    for after, dropped in ((3, True), (0, False)):
        cs = niche(ga_period=0, p_mutation=1.0, p_crossover=0.0, subsume_after=after)
        cs.add_rule('####', '1000', 10.0)
        for _ in range(3):   # rewarded 3 times, no GA yet
            cs.act('1000')
            cs.reinforce(3.0)
        cs.params = dataclasses.replace(cs.params, ga_period=1)
        cs.act('1000')
        cs.reinforce(3.0)    # the GA: every position mutates, #### -> 1000
        assert cs.counters['ga_runs'] == 1
        children = [r.condition for r in cs.rules() if r.condition != '####']
        assert children == ([] if dropped else ['1000']), (after, children)


def test_the_most_general_experienced_right_rule_subsumes_its_action_set():
    """Action-set subsumption removes covered general rules; specific ones and others stay."""
    cs = niche(ga_period=0, subsume_after=2)
    for condition in ('1###', '10##', '1#0#', '1000', '0###'):
        cs.add_rule(condition, '1000', 10.0)
    cs.add_rule('#0##', '1000', 10.0)      # not covered by 1###
    cs.act('1000')
    cs.reinforce(3.0)
    assert cs.size == 6                    # nothing is experienced yet
    cs.act('1000')
    cs.reinforce(3.0)
    assert sorted(r.condition for r in cs.rules()) == ['#0##', '0###', '1###', '1000']


def test_general_covering_covers_only_actions_no_matching_rule_advocates():
    """cover_p_hash > 0: the actions absent from the match set; none once a rule is proven."""
    cs = system(condition_bits=6, action_bits=2, covering=True, cover_all_actions=True,
                cover_p_hash=0.5, action_set=True)
    cs.add_rule('1#####', '01', 10.0)
    cs.act('101010')
    assert cs.counters['covered'] == 3
    assert sorted(r.action for r in cs.rules()) == ['00', '01', '10', '11']
    for rule in cs.rules():
        assert matches(rule.condition, '101010')
    proven = system(condition_bits=6, action_bits=2, covering=True, cover_all_actions=True,
                    cover_p_hash=0.5, action_set=True)
    proven.add_rule('1#####', '01', 10.0)
    proven.act('111111')
    proven.reinforce(3.0)                  # the rules of action 01 are proven right
    covered = proven.counters['covered']
    proven.act('100000')
    assert proven.counters['covered'] == covered


def test_the_pending_message_survives_save_and_load(tmp_path):
    """The niche GA breeds on the pending cycle's message: a loaded system does the same."""
    a = niche(p_mutation=0.5, max_size=30, seed=3)
    a.add_rule('1###', '1000', 10.0)
    a.act('1000')
    a.save(tmp_path / 'store.json')
    b = niche(p_mutation=0.5, max_size=30, seed=4)
    b.load(tmp_path / 'store.json')
    for cs in (a, b):
        cs.reinforce(3.0)
    assert a.state() == b.state() and a.size > 1


def test_presets_are_the_defaults_and_the_papers_mechanisms():
    """'default' is Params(); 'paper' turns every addition and covering off; unknown raises."""
    assert Params.preset('default') == Params()
    assert Params.preset('default', max_size=80).max_size == 80
    paper = Params.preset('paper')
    assert not (paper.covering or paper.action_set or paper.ga_niche or paper.punish_removes
                or paper.protect_experienced or paper.remove_punished_general
                or paper.ga_drop_copies or paper.remove_known_wrong or paper.pay_specificity)
    assert paper.others_punishment == 0 and paper.subsume_after == 0 and paper.bid2 == 0
    assert paper.ga_period > 0 and paper.initial_size > 0 and paper.sigma_bid > 0
    assert paper.tax_life > 0 and paper.tax_bid > 0 and paper.initial_size < paper.max_size
    with pytest.raises(ValueError, match='unknown preset'):
        Params.preset('xcs')


def test_the_paper_preset_learns_by_its_ga_alone():
    """No covering: the store changes only by the GA; with it off the store never changes."""
    for period in (100, 0):
        cs = ClassifierSystem(4, 4, Params.preset('paper', ga_period=period), seed=1)
        gen = np.random.default_rng(5)
        for _ in range(1000):
            m = DIRECTIONS[int(gen.integers(9))]
            action = cs.act(m)
            if action is not None:
                cs.reinforce(3.0 if action == m else -20.0)
        c = cs.counters
        assert c['covered'] == 0 and (c['offspring'] > 0) == (period > 0)
        assert cs.size == cs.params.initial_size + c['offspring'] - c['removed']


def multiplexer_accuracy(ga_period, seed, steps=6000, last=1000):
    """Return the proportion right over the last ``last`` of ``steps`` 11-bit multiplexer steps."""
    params = Params.preset('default', max_size=800, initial_size=0, cover_p_hash=0.5,
                           ga_period=ga_period)
    cs = ClassifierSystem(11, 1, params, seed=seed)
    gen = np.random.default_rng([seed, 11])
    right = 0
    for step in range(steps):
        m = random_message(gen, 11)
        ok = cs.act(m) == m[3 + int(m[:3], 2)]
        cs.reinforce(3.0 if ok else -20.0)
        right += ok and step >= steps - last
    return right / last


def test_the_niche_ga_generalises_on_the_multiplexer():
    """
    11-bit multiplexer, 6,000 steps: the GA finds the general rules; without it, far fewer.

    With the GA off the same engine keeps the covered rules (half their positions #) and only
    removes the wrong ones (scripts/bench_multiplexer.py measures both on 10 seeds).
    """
    on = [multiplexer_accuracy(1, seed) for seed in range(2)]
    off = [multiplexer_accuracy(0, seed) for seed in range(2)]
    assert min(on) >= 0.95 and max(off) < min(on) - 0.03, (on, off)


def test_an_untested_general_rule_wins_only_where_it_was_rewarded():
    """
    prove_generality: a general rule rewarded on one message does not win on another.

    ``1##0 -> 1000`` is rewarded on 1000; on 1100 it outbids the specific rule there (bid 2.1
    against 1.0) but does not win until it is also rewarded on 1010; alone on 1010 it bids as
    usual. Without prove_generality it wins on 1100 at once.
    """
    for proven in (True, False):
        cs = niche(ga_period=0, prove_generality=proven)
        cs.add_rule('1##0', '1000', 20.0)
        cs.add_rule('1100', '1100', 10.0)
        assert cs.act('1000') == '1000'
        cs.reinforce(3.0)
        assert cs.act('1100') == ('1100' if proven else '1000'), proven
        assert cs.act('1010') == '1000'   # nothing else matches
        cs.reinforce(3.0)
        assert cs.act('1100') == '1000'   # rewarded on two messages


def test_the_evidence_of_generality_survives_save_and_load(tmp_path):
    """A store saved with prove_generality loads with it; a file without it frees every rule."""
    cs = niche(ga_period=0, prove_generality=True)
    cs.add_rule('1##0', '1000', 20.0)
    cs.add_rule('1100', '1100', 10.0)
    cs.act('1000')
    cs.reinforce(3.0)
    cs.save(tmp_path / 'store.json')
    cs.save(tmp_path / 'store.npz', binary=True)
    for name in ('store.json', 'store.npz'):
        loaded = ClassifierSystem.from_file(tmp_path / name)
        assert loaded.act('1100') == '1100', name
    data = json.loads((tmp_path / 'store.json').read_text())
    assert data.pop('evidence') == [[8, 0], [0, 2 ** 64 - 1]]
    (tmp_path / 'old.json').write_text(json.dumps(data))
    assert ClassifierSystem.from_file(tmp_path / 'old.json').act('1100') == '1000'


def test_the_niche_ga_drops_an_offspring_the_record_shows_wrong():
    """ga_drop_known_wrong: ``#### -> 1000`` is not added once ``0100 -> 0100`` is proven."""
    for drop in (True, False):
        cs = niche(ga_period=0, p_mutation=1.0, p_crossover=0.0, ga_drop_known_wrong=drop)
        cs.add_rule('1000', '1000', 10.0)
        cs.add_rule('0100', '0100', 10.0)
        cs.act('0100')
        cs.reinforce(3.0)                  # the record: 0100's answer is 0100
        cs.params = dataclasses.replace(cs.params, ga_period=1)
        cs.act('1000')
        cs.reinforce(3.0)                  # the GA: every position mutates, 1000 -> ####
        children = [r.condition for r in cs.rules()[2:]]
        assert children == ([] if drop else ['####']), drop
