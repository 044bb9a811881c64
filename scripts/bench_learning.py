#!/usr/bin/env python3
"""
Learning benchmark: RMLGS against other learners, on every environment type, same world seeds.

Every learner runs in the same pure-core loop (``rmlgs_ros.core.experiment.Experiment``: the same
world, routing, reinforcement program and +3 / -20 as the ROS 2 nodes, which give records
identical to it); only the three responders (LCS-C, LCS-1, LCS-2) are swapped:

- ``rmlgs``: the project's classifier systems with default parameters (or an ablation variant);
- ``table``: a greedy lookup table per LCS: the sample average of the rewards each (input,
  action) has earned; an untried action counts 0, so untried actions come before punished ones;
  ties are broken at random;
- ``xcs``: XCS through the ``xcsf`` package (``requirements/bench.txt``; skipped with a line
  saying so when it is not importable); parameters in ``XCS_PARAMS``; the reward is mapped
  linearly from [-20, +3] to [0, 1000] (correct 1000, wrong 0), one-step (gamma 0), greedy
  action selection (p_explore 0) with learning and the EA on every step;
- ``random`` (a random bit, 4 random bits) and ``optimal`` (the emergency bit, the sensed
  direction).

Figures per run and LCS: mistakes (wrong responses), the first perfect block (a block of 50
responses of that LCS all correct), the step at which all three have had one, forgetting (a
mistake, after that LCS's first perfect block, on an input it had answered correctly before),
P (correct / responses) at 1k / 5k / 20k steps, the catch rate, and for the classifier
systems the kind of rule that won each mistake (a general rule, a GA offspring or a specific
one; tried or not; on a message new to that LCS or not). Tables give the median and
interquartile range over seeds. ``--preset`` chooses the engine preset of ``rmlgs``
(``PRESETS``). ``--ablation`` runs the default against each mechanism switched off instead; with
``--preset P`` (not ``default``), P against P plus each of the default's additions alone.

The prior-free expectation of a run (``prior_free``) is what a learner that knows nothing of
which actions are right, and generalises nothing from one message to another, is expected to get
wrong: it tries a message's untried actions in an order that does not depend on which one is
right, so its mistakes on a message with ``c`` right actions of ``K``, had ``m`` times, are
``sum(P(the first i tries all wrong), i = 1..m)``. Given the messages each LCS had in that run, a
learner's mistakes minus this is the gain (below 0) that generalisation earned it. LCS-C's
one-bit bound (``OneBit``) is what a Bayes-optimal learner that knows the answer is one of the
input bits makes on LCS-C's messages of the run, in their order (a tie counts half a mistake).

  scripts/bench_learning.py [--seeds 10] [--first-seed 0] [--steps 20000] [--envs 1 2 3 4]
                            [--preset default] [--ablation] [--json PATH] [--workers N]
                            [--learners rmlgs table xcs random optimal]
  scripts/bench_learning.py --speed --steps 5000 --envs 1 4 [--pairs 5]

``--speed`` measures the classifier systems' cost against the table's in the same loop: it runs
``Experiment.step`` alone (no figures kept) ``--steps`` times with each learner on seed 1, the two
alternating in this process, ``--pairs`` times per env type, in CPU time, and prints each
learner's steps/s (median of the pairs) and their ratio rmlgs / table (median of the pairs'
ratios).

Run it with a venv's python, e.g. ``.venv/jazzy/bin/python scripts/bench_learning.py``.
"""

import collections
import concurrent.futures
import math
import os
import platform
import statistics
import sys
import time

import numpy as np
from rmlgs_ros.core.classifier import Params, PRESETS
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.reinforcement import judge
from rmlgs_ros.core.roles import MOVERS, SPECS, stream_seed
from rmlgs_ros.core.world import ENV_TYPES, WorldConfig
import yaml

try:
    import xcsf
except ImportError:  # an optional benchmark dependency
    xcsf = None

LCS = tuple(SPECS)
LABEL = {'lcs_c': 'LCS-C', 'lcs_1': 'LCS-1', 'lcs_2': 'LCS-2', 'system': 'system'}
BLOCK = 50
CHECKPOINTS = (1000, 5000, 20000)
WIDTH = {'lcs_c': 16, 'lcs_1': 17, 'lcs_2': 17}
LEARNERS = ('rmlgs', 'table', 'xcs', 'random', 'optimal')
# The reference catch rate each env type must reach: the mean over 10 seeds of 20,000 steps.
CATCH_BEFORE = {1: 0.919, 2: 0.945, 3: 0.914, 4: 0.970}
FORGETTING_TARGET = 0
LCS_C_TARGET = 3  # LCS-C's median mistakes in every env type
MOVERS_TARGET = 1.0  # LCS-1's and LCS-2's mean mistakes minus the prior-free expectation
XCS_PARAMS = {
    'pop_size': 400, 'beta': 0.2, 'alpha': 0.1, 'nu': 5, 'e0': 10.0, 'delta': 0.1,
    'theta_del': 20, 'init_fitness': 0.01, 'init_error': 0.0, 'theta_sub': 20,
    'set_subsumption': False, 'pop_init': False, 'loss_func': 'mae', 'p_explore': 0.0,
    'gamma': 0.0,
    'condition': {'type': 'ternary', 'args': {'bits': 1, 'p_dontcare': 0.33}},
    'action': {'type': 'integer'}, 'prediction': {'type': 'constant'},
    'ea': {'select_type': 'roulette', 'theta_ea': 25, 'lambda': 2, 'p_crossover': 0.8,
           'err_reduc': 1.0, 'fit_reduc': 0.1, 'pred_reset': False, 'subsumption': True},
}
# --ablation: each mechanism switched off, or on (+) if it is off by default.
ABLATIONS = {
    'default': {},
    'no GA': {'ga_period': 0},
    'no covering of every action (one random rule when nothing matches)':
        {'cover_all_actions': False},
    'no specificity in the bid (bid2 0)': {'bid2': 0.0},
    'no bid noise (sigma_bid 0)': {'sigma_bid': 0.0},
    'winner alone reinforced (no action set)': {'action_set': False},
    'no punishment for the others': {'others_punishment': 0.0},
    'punished general rules kept': {'remove_punished_general': False},
    '+ protection of experienced rules': {'protect_experienced': True},
    'GA keeps copies': {'ga_drop_copies': False},
    '+ removal of known-wrong general rules': {'remove_known_wrong': True},
    'no subsumption': {'subsume_after': 0},
    'no proof of generality': {'prove_generality': False},
    'GA keeps children the record shows wrong': {'ga_drop_known_wrong': False},
    'the panmictic GA (every 100 cycles, over the whole store)': PRESETS['panmictic'],
    'the paper preset': PRESETS['paper'],
    'no initial random rules': {'initial_size': 0},
    'no initial random rules, no GA': {'initial_size': 0, 'ga_period': 0},
    'no life tax': {'tax_life': 0.0},
    'no bid tax': {'tax_bid': 0.0},
}
# --preset P --ablation: the default's additions to a preset, each alone on top of it.
ADDITIONS = {
    'covering of every action': ('covering', 'cover_all_actions'),
    'specificity in the bid': ('bid2',),
    'the action set': ('action_set',),
    'punishment for the others': ('others_punishment',),
    'removal of punished general rules': ('remove_punished_general',),
    'GA drops copies': ('ga_drop_copies',),
    'the niche GA': ('ga_niche', 'ga_period', 'offspring_strength'),
    'subsumption': ('subsume_after',),
    'proof of generality': ('prove_generality',),
    'GA drops children the record shows wrong': ('ga_drop_known_wrong',),
}


def additions(preset: str) -> dict:
    """Return the rows of ``--preset P --ablation``: the preset, each addition alone, all."""
    default, own = Params().to_dict(), PRESETS[preset]
    rows = {f'the {preset} preset': {}}
    for label, names in ADDITIONS.items():
        if any(own.get(n, default[n]) != default[n] for n in names):
            rows[f'+ {label}'] = {n: default[n] for n in names}
    others = [n for n in own if own[n] != default[n]
              and not any(n in names for names in ADDITIONS.values())]
    if others:
        rows["+ the default's " + ', '.join(others)] = {n: default[n] for n in others}
    rows['+ all of them (the default)'] = {n: default[n] for n in own}
    return rows


class NoSystem:
    """Stands for a responder's classifier system: no cycles, so Experiment samples no rows."""

    counters = {'cycles': 0}


class Table:
    """Greedy lookup table: sample-average reward per (input, action); untried counts 0."""

    system = NoSystem

    def __init__(self, action_bits, seed):
        self.actions = 1 << action_bits
        self.bits = action_bits
        self.sums, self.counts = {}, {}
        self.rng = np.random.default_rng(seed)
        self.last = None

    def respond(self, message):
        sums = self.sums.setdefault(message, np.zeros(self.actions))
        counts = self.counts.setdefault(message, np.zeros(self.actions))
        value = np.divide(sums, counts, out=np.zeros(self.actions), where=counts > 0)
        best = np.flatnonzero(value == value.max())
        action = int(best[self.rng.integers(best.size)])
        self.last = message, action
        return format(action, f'0{self.bits}b')

    def reward(self, reward):
        message, action = self.last
        self.sums[message][action] += reward
        self.counts[message][action] += 1
        return True


class Xcs:
    """XCS (``xcsf``): ternary conditions, integer actions, one-step, greedy, always learning."""

    system = NoSystem

    def __init__(self, condition_bits, action_bits, seed):
        self.bits = action_bits
        self.xcs = xcsf.XCS(x_dim=condition_bits, y_dim=1, n_actions=1 << action_bits,
                            omp_num_threads=1, random_state=int(seed[1] ^ seed[0]) % 2 ** 31,
                            max_trials=1, perf_trials=1000, **XCS_PARAMS)

    def respond(self, message):
        self.xcs.init_trial()
        self.xcs.init_step()
        action = self.xcs.decision(np.array([float(c) for c in message]), True)
        return format(int(action), f'0{self.bits}b')

    def reward(self, reward):
        self.xcs.update((reward + 20.0) / 23.0 * 1000.0, True)
        self.xcs.end_step()
        self.xcs.end_trial()
        return True


class Fixed:
    """A controller that does not learn: ``random`` or ``optimal``."""

    system = NoSystem

    def __init__(self, name, kind, seed):
        self.name, self.kind = name, kind
        self.rng = np.random.default_rng(seed)
        self.bits = SPECS[name].action_bits

    def respond(self, message):
        if self.kind == 'optimal':
            return message[0] if self.name == 'lcs_c' else message
        return format(int(self.rng.integers(1 << self.bits)), f'0{self.bits}b')

    def reward(self, reward):
        return True


def make_experiment(env_type, seed, learner, overrides):
    """Return an Experiment on this world seed whose responders are those of ``learner``."""
    params = Params.from_dict(overrides)
    experiment = Experiment(WorldConfig(env_type=env_type),
                            params={name: params for name in LCS}, seed=seed)
    for name, spec in SPECS.items():
        own = stream_seed(seed, f'{learner}_{name}')
        if learner == 'table':
            experiment.lcs[name] = Table(spec.action_bits, own)
        elif learner == 'xcs':
            experiment.lcs[name] = Xcs(spec.condition_bits, spec.action_bits, own)
        elif learner in ('random', 'optimal'):
            experiment.lcs[name] = Fixed(name, learner, own)
    return experiment


def winner_kind(responder) -> str:
    """Return what kind of rule won the responder's last cycle (rmlgs), or '' (other learners)."""
    system = getattr(responder, 'system', None)
    rule = getattr(system, 'pending_winner', None)
    if rule is None:
        return ''
    kind = 'offspring' if system.winner_is_offspring else \
        'specific' if rule.specificity == system.condition_bits else 'general'
    return f'{kind} {"untried" if rule.rewarded == rule.punished == 0 else "tried"}'


def watch_winners(experiment) -> dict:
    """Make each responder note the kind of its winner; return name -> the latest kind."""
    kinds = {}
    for name, responder in experiment.lcs.items():
        def respond(message, respond=responder.respond, responder=responder, name=name):
            action = respond(message)
            kinds[name] = winner_kind(responder)
            return action
        responder.respond = respond
    return kinds


def prior_free(name: str, had: collections.Counter) -> float:
    """Return the expected mistakes of a prior-free learner on the messages ``had`` (see top)."""
    bits = SPECS[name].action_bits
    actions = [format(a, f'0{bits}b') for a in range(1 << bits)]
    total = 0.0
    for message, times in had.items():
        observation = message if name == 'lcs_c' else '0' + message
        wrong = sum(not judge(name, observation, a) for a in actions)
        total += sum(math.comb(wrong, i) / math.comb(len(actions), i)
                     for i in range(1, min(times, wrong) + 1))
    return total


class OneBit:
    """The one-bit bound: the majority of the input bits still consistent answers, online."""

    def __init__(self):
        self.bits, self.mistakes = list(range(SPECS['lcs_c'].condition_bits)), 0.0

    def see(self, observation: str) -> None:
        """Answer ``observation`` by the majority, count the mistake, keep the bits right."""
        right = [i for i in self.bits if judge('lcs_c', observation, observation[i])]
        wrong = len(self.bits) - len(right)
        self.mistakes += 1.0 if wrong > len(right) else 0.5 if wrong == len(right) else 0.0
        self.bits = right


def one_run(env_type, seed, steps, learner, overrides=None):
    """Run one learner on one (environment type, seed); return its figures."""
    experiment = make_experiment(env_type, seed, learner, overrides or {})
    winners = watch_winners(experiment)
    why = {name: collections.Counter() for name in LCS}  # 'new specific untried': count
    had = {name: collections.Counter() for name in LCS}  # message: times that LCS had it
    mistakes = dict.fromkeys(LCS, 0)
    forgetting = dict.fromkeys(LCS, 0)
    responses = dict.fromkeys((*LCS, 'system'), 0)
    correct = dict.fromkeys((*LCS, 'system'), 0)
    block = dict.fromkeys(LCS, 0)
    first_perfect = dict.fromkeys(LCS)
    known = {name: set() for name in LCS}
    p_at, episodes, caught, bound = {}, 0, 0, OneBit()
    start = time.perf_counter()
    for _ in range(steps):
        r = experiment.step()
        observation = r['observation']
        bound.see(observation)
        for name, ok, message in (('lcs_c', r['lcs_c_correct'], observation),
                                  (r['lcs'], r['lcs_correct'], observation[1:])):
            responses[name] += 1
            had[name][message] += 1
            correct[name] += ok
            block[name] += ok
            if ok:
                known[name].add(message)
            else:
                mistakes[name] += 1
                if first_perfect[name] is not None and message in known[name]:
                    forgetting[name] += 1
                if winners.get(name):
                    kind = ('seen ' if had[name][message] > 1 else 'new ') + winners[name]
                    why[name][kind] += 1
            if responses[name] % BLOCK == 0:
                if block[name] == BLOCK and first_perfect[name] is None:
                    first_perfect[name] = r['step']
                block[name] = 0
        responses['system'] += 1
        correct['system'] += r['lcs_c_correct'] and r['lcs_correct']
        if 'outcome' in r:
            episodes += 1
            caught += r['outcome'] == 'caught'
        if r['step'] + 1 in CHECKPOINTS:
            p_at[r['step'] + 1] = {n: correct[n] / responses[n] if responses[n] else None
                                   for n in responses}
    elapsed = time.perf_counter() - start
    firsts = list(first_perfect.values())
    return {'env_type': env_type, 'seed': seed, 'steps': steps, 'learner': learner,
            'overrides': overrides or {}, 'mistakes': mistakes, 'forgetting': forgetting,
            'first_perfect_block': first_perfect,
            'all_three_perfect': None if None in firsts else max(firsts),
            'P_at': {str(k): v for k, v in p_at.items()},
            'P': {n: correct[n] / responses[n] if responses[n] else None for n in responses},
            'episodes': episodes, 'catch_rate': caught / episodes if episodes else None,
            'mistakes_by_winner': why,
            'prior_free': {n: prior_free(n, had[n]) for n in LCS},
            'one_bit_bound': bound.mistakes, 'steps_per_second': steps / elapsed}


def speed_lines(envs, steps, pairs, overrides, seed=1):
    """Return the lines of ``--speed``: steps/s of rmlgs and the table, alternating, CPU time."""
    lines = [f'speed: {steps} steps, seed {seed}, {pairs} pairs per env type, CPU time, rmlgs '
             f'with {overrides or "the defaults"}; steps/s median [min-max] of the pairs']
    for env in envs:
        rates = {'rmlgs': [], 'table': []}
        for _ in range(pairs):
            for learner, got in rates.items():
                experiment = make_experiment(env, seed, learner, overrides)
                began = time.process_time()
                for _ in range(steps):
                    experiment.step()
                got.append(steps / (time.process_time() - began))
        ratios = [a / b for a, b in zip(rates['rmlgs'], rates['table'])]
        lines.append(f'env {env}: ' + '; '.join(
            f'{k} {statistics.median(v):.0f} [{min(v):.0f}-{max(v):.0f}]'
            for k, v in rates.items())
            + f'; rmlgs / table {statistics.median(ratios):.2f} '
              f'[{min(ratios):.2f}-{max(ratios):.2f}]')
    return lines


def _one_run(task):
    return one_run(*task)


def median_iqr(values, sep='-'):
    """Return 'median [q1-q3]' of the values (None counts as never: 'never' if the median is)."""
    got = sorted(v for v in values if v is not None)
    if len(got) * 2 <= len(values):
        return 'never'
    padded = got + [np.inf] * (len(values) - len(got))
    q1, med, q3 = (padded[min(len(padded) - 1, int(np.floor(q * (len(padded) - 1) + 0.5)))]
                   for q in (0.25, 0.5, 0.75))
    text = (lambda v: 'never' if not np.isfinite(v) else f'{v:g}')
    return f'{text(med)} [{text(q1)}{sep}{text(q3)}]'


def median(values):
    values = [np.inf if v is None else v for v in values]
    return float(np.median(values)) if values else None


def table_lines(runs, rows, env_types):
    """Return the figures table: one line per (env type, row label), medians [IQR] over seeds."""
    lines = [f'{"env":>3} {"learner":<34}| {"mistakes LCS-C":<16}| {"LCS-1":<17}| '
             f'{"LCS-2":<17}| {"all 3 perfect at":<19}| {"forgetting":<11}| {"LCS-C forget":<12}'
             f'| catch | P system @1k/5k/20k']
    lines.append('-' * len(lines[0]))
    for e in env_types:
        for label in rows:
            rs = [r for r in runs if r['env_type'] == e and r['row'] == label]
            if not rs:
                continue
            forget = sum(sum(r['forgetting'].values()) for r in rs)
            forget_c = sum(r['forgetting']['lcs_c'] for r in rs)
            p = ' / '.join(
                f'{median(r["P_at"].get(str(c), {}).get("system") for r in rs):.3f}'
                for c in CHECKPOINTS if c <= rs[0]['steps'])
            lines.append(
                f'{e:>3} {label[:33]:<34}| '
                + ''.join(f'{median_iqr([r["mistakes"][n] for r in rs]):<{WIDTH[n]}}| '
                          for n in LCS)
                + f'{median_iqr([r["all_three_perfect"] for r in rs]):<19}| {forget:<11}| '
                + f'{forget_c:<12}| {median([r["catch_rate"] for r in rs]):.3f} | {p}')
    return lines


def why_lines(runs, rows, env_types):
    """Return, per row and LCS, the mistakes by the kind of rule that won, summed over runs."""
    lines = []
    for label in rows:
        rs = [r for r in runs if r['row'] == label and r['env_type'] in env_types]
        if not any(r['mistakes_by_winner'][n] for r in rs for n in LCS):
            continue  # not a classifier system
        for n in LCS:
            total = sum((collections.Counter(r['mistakes_by_winner'][n]) for r in rs),
                        collections.Counter())
            parts = ', '.join(f'{k} {v}' for k, v in total.most_common())
            lines.append(f'{label[:33]:<34}{LABEL[n]:<6} {sum(total.values()) / len(rs):6.1f} '
                         f'a run: {parts or "none"}')
    return lines


def targets(runs, env_types, row='rmlgs'):
    """Return the lines of the targets for ``row``, beside the table (same world seeds)."""
    ours = [r for r in runs if r['row'] == row]
    table = [r for r in runs if r['row'] == 'table']
    if not ours or not table:
        return ['targets: need both the rmlgs and the table rows']
    forget = sum(sum(r['forgetting'].values()) for r in ours)
    lines = [f'forgetting <= {FORGETTING_TARGET} over all {len(ours)} runs: {forget} -> '
             + ('holds' if forget <= FORGETTING_TARGET else 'MISSED')]
    gain = {n: statistics.mean(r['mistakes'][n] - r['prior_free'][n] for r in ours)
            for n in MOVERS}
    lines.append(f'LCS-1 / LCS-2 mistakes minus the prior-free expectation, mean <= '
                 f'{MOVERS_TARGET:+g}: ' + '; '.join(
                     f'{LABEL[n]} {g:+.1f} ' + ('ok' if g <= MOVERS_TARGET else 'MISSED')
                     for n, g in gain.items()))
    for e in env_types:
        o = [r for r in ours if r['env_type'] == e]
        t = [r for r in table if r['env_type'] == e]
        mc, mt = median([r['mistakes']['lcs_c'] for r in o]), \
            median([r['mistakes']['lcs_c'] for r in t])
        ao = median([r['all_three_perfect'] for r in o])
        at = median([r['all_three_perfect'] for r in t])
        catch = statistics.mean(r['catch_rate'] for r in o)
        lines.append(
            f'env {e}: LCS-C median {mc:g} (table {mt:g}) <= {LCS_C_TARGET}: '
            + ('ok' if mc <= LCS_C_TARGET else 'MISSED') + f'; all 3 perfect {ao:g} vs table '
            f'{at:g}; catch (mean) {catch:.3f} vs before {CATCH_BEFORE[e]:.3f} '
            + ('ok' if round(catch, 3) >= CATCH_BEFORE[e] else 'MISSED'))
    lines.append('Paired, same world seeds: mistakes rmlgs - table per seed, median [IQR]; '
                 'seeds with fewer / as many / more mistakes than the table')
    for e in env_types:
        pair = {(r['seed']): r for r in table if r['env_type'] == e}
        parts = []
        for n in LCS:
            d = [r['mistakes'][n] - pair[r['seed']]['mistakes'][n]
                 for r in ours if r['env_type'] == e and r['seed'] in pair]
            fewer, same = sum(x < 0 for x in d), sum(x == 0 for x in d)
            more = len(d) - fewer - same
            parts.append(f'{LABEL[n]} {median_iqr(d, ", ")} {fewer}/{same}/{more}')
        lines.append(f'env {e}: ' + '; '.join(parts))
    return lines


def prior_free_lines(runs, rows, env_types):
    """Return, per row and LCS, mistakes minus the run's prior-free expectation over the runs."""
    lines = []
    for label in rows:
        rs = [r for r in runs if r['row'] == label and r['env_type'] in env_types]
        parts = []
        for n in LCS:
            d = [r['mistakes'][n] - r['prior_free'][n] for r in rs]
            parts.append(f'{LABEL[n]} {statistics.mean(d):+6.1f} '
                         f'({statistics.mean(r["prior_free"][n] for r in rs):5.1f} expected)')
        bound = [r['one_bit_bound'] for r in rs]
        lines.append(f'{label[:33]:<34}' + '; '.join(parts) + f'; LCS-C one-bit bound mean '
                     f'{statistics.mean(bound):.2f}, median {statistics.median(bound):g}')
    return lines


def name_value(item: str) -> tuple:
    """Return the (name, YAML value) of a ``NAME=VALUE`` of ``--set``."""
    name, _, value = item.partition('=')
    return name, yaml.safe_load(value)


def add_arguments(parser):
    """Add the benchmark's options to ``parser``; return it."""
    parser.add_argument('--seeds', type=int, default=10, help='seeds per environment type')
    parser.add_argument('--first-seed', type=int, default=0, help='the first seed (default 0)')
    parser.add_argument('--steps', type=int, default=20000, help='steps per run')
    parser.add_argument('--envs', type=int, nargs='+', default=sorted(ENV_TYPES),
                        help='environment types')
    parser.add_argument('--learners', nargs='+', default=list(LEARNERS), choices=LEARNERS)
    parser.add_argument('--ablation', action='store_true',
                        help='the default against each mechanism switched off (and the table)')
    parser.add_argument('--rows', nargs='+', metavar='LABEL',
                        help='with --ablation: only these rows (and the table)')
    parser.add_argument('--preset', default='default', choices=list(PRESETS),
                        help=f'the engine preset of rmlgs: {", ".join(PRESETS)} (default: '
                        'default); with --ablation, each row is the preset with one of '
                        "the default's additions (ADDITIONS)")
    parser.add_argument('--set', nargs='+', default=[], metavar='NAME=VALUE', type=name_value,
                        help='classifier-system parameters over the preset (YAML values)')
    parser.add_argument('--speed', action='store_true',
                        help='only the steps/s of rmlgs against the table (see the top)')
    parser.add_argument('--pairs', type=int, default=5, help='with --speed: runs of each')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help='runs at once (processes; default: the CPUs)')
    return parser


def main(argv=None):
    """Run the benchmark."""
    import benchlib  # next to this script (the tests import this module by its path)
    args = add_arguments(benchlib.Arguments(__doc__)).parse_args(argv)
    base = {**PRESETS[args.preset], **dict(args.set)}
    if args.speed:
        print('\n'.join(speed_lines(args.envs, args.steps, args.pairs, base)))
        return 0
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    variants = ABLATIONS if args.preset == 'default' else additions(args.preset)
    if set(args.rows or ()) - set(variants):
        print(f'--rows: unknown {sorted(set(args.rows) - set(variants))}; '
              f'the rows: {list(variants)}')
        return 2
    if args.ablation:
        jobs = [(label, 'rmlgs', {**base, **o}) for label, o in variants.items()
                if not args.rows or label in args.rows] \
            + [('table', 'table', {})]
    else:
        jobs = [(learner, learner, base) for learner in args.learners]
    if xcsf is None and any(j[1] == 'xcs' for j in jobs):
        print('xcs: skipped, the xcsf package is not importable '
              '(pip install -r requirements/bench.txt)')
        jobs = [j for j in jobs if j[1] != 'xcs']
    print(f'bench_learning: {len(args.envs)} env types x {len(seeds)} seeds x {args.steps} '
          f'steps, preset {args.preset}, pure core, {args.workers} worker(s) '
          f'(python {platform.python_version()}, {os.cpu_count()} CPUs)', flush=True)
    start = time.perf_counter()
    tasks = [(e, s, args.steps, learner, overrides)
             for _, learner, overrides in jobs for e in args.envs for s in seeds]
    with concurrent.futures.ProcessPoolExecutor(args.workers) as pool:
        runs = list(pool.map(_one_run, tasks))
    per_job = len(args.envs) * len(seeds)
    for i, (label, _, _) in enumerate(jobs):
        mine = runs[i * per_job:(i + 1) * per_job]
        for run in mine:
            run['row'] = label
        print(f'  {label}: {sum(r["steps"] / r["steps_per_second"] for r in mine):.0f} s '
              'of runs', flush=True)
    wall = time.perf_counter() - start
    rows = [j[0] for j in jobs]
    print()
    print('Median [interquartile range] over seeds; forgetting: sum over the seeds of the env '
          'type (all three LCS; LCS-C alone); catch: median catch rate; P: median')
    print('\n'.join(table_lines(runs, rows, args.envs)))
    print()
    print("Where the classifier systems' mistakes come from: the rule that won each mistake "
          '(new: a message that LCS had not had before; untried: never rewarded nor punished), '
          f'summed over the {per_job} runs of a row')
    print('\n'.join(why_lines(runs, rows, args.envs)))
    print()
    print('Mistakes minus the prior-free expectation of the same run (see the top of '
          f'scripts/bench_learning.py), mean over the {per_job} runs of a row')
    print('\n'.join(prior_free_lines(runs, rows, args.envs)))
    print()
    target = next(iter(variants)) if args.ablation else 'rmlgs'
    print(f'Targets ({target} row, preset {args.preset}):')
    print('\n'.join(targets(runs, args.envs, target)))
    rate = median([r['steps_per_second'] for r in runs if r['learner'] == 'rmlgs'])
    rate = 'no' if rate is None else f'{rate:.0f}'
    print(f'\n{len(runs)} runs in {wall:.0f} s; rmlgs median {rate} steps/s per run')
    benchlib.write_json(args.json, {'steps': args.steps, 'seeds': seeds, 'preset': args.preset,
                                    'env_types': args.envs, 'ablation': args.ablation,
                                    'xcs_params': XCS_PARAMS, 'wall_s': wall, 'runs': runs})
    return 0


if __name__ == '__main__':
    sys.exit(main())
