#!/usr/bin/env python3
"""
Engine benchmark: the classifier system alone on the 11- and 20-bit Boolean multiplexers.

A multiplexer's input is ``k`` address bits then ``2**k`` data bits; the right answer is the data
bit the address points at. A lookup table sees under 10% of the 20-bit multiplexer's 1,048,576
inputs in 100,000 steps, so only a learner that generalises gets near 1.0 there. Learners, in the
same run and on the same inputs:

- ``GA``: ``ClassifierSystem`` with the default engine (the niche GA), the problem's store size
  (``STORE``), no initial random rules and general covering (``cover_p_hash`` 0.5);
- ``no GA``: the same with ``ga_period`` 0;
- ``table``: a greedy lookup table (sample-average reward per input and action; untried
  actions first, ties at random);
- ``xcsf``: XCS (the ``xcsf`` package) with its usual multiplexer settings (``XCS_PARAMS``, the
  population ``STORE``); explore and exploit trials alternate, and only exploit trials are
  responses (so it has half as many learning trials as the others have steps).

Every step a uniformly random input goes to the learner; a right answer earns +3, a wrong one
-20 (``xcsf``: 1000 and 0). Accuracy is online: the proportion right over the last 1,000
responses. The table gives, per learner, the median [interquartile range] over ``--seeds`` seeds
of the final accuracy and of the first step at which that window is at least 99% right.

  scripts/bench_multiplexer.py [--seeds 10] [--sizes 20 11] [--steps20 100000]
                               [--steps11 30000] [--json PATH]

Run it with a venv's python, e.g. ``.venv/jazzy/bin/python scripts/bench_multiplexer.py``.
"""

import argparse
import collections
import json
import sys
import time

import numpy as np
from rmlgs_ros.core.classifier import ClassifierSystem, Params

try:
    import xcsf
except ImportError:  # an optional benchmark dependency
    xcsf = None

WINDOW = 1000
GOOD = 0.99
ADDRESS_BITS = {6: 2, 11: 3, 20: 4}
STORE = {6: 400, 11: 800, 20: 2000}  # the engine's max_size and xcsf's population
ENGINE = {'initial_size': 0, 'cover_p_hash': 0.5}
LEARNERS = ('GA', 'no GA', 'table', 'xcsf')
XCS_PARAMS = {
    'beta': 0.2, 'alpha': 0.1, 'nu': 5, 'e0': 10.0, 'delta': 0.1, 'theta_del': 20,
    'init_fitness': 0.01, 'init_error': 0.0, 'theta_sub': 20, 'set_subsumption': False,
    'pop_init': False, 'loss_func': 'mae', 'p_explore': 0.9, 'gamma': 0.0,
    'condition': {'type': 'ternary', 'args': {'bits': 1, 'p_dontcare': 0.33}},
    'action': {'type': 'integer'}, 'prediction': {'type': 'constant'},
    'ea': {'select_type': 'roulette', 'theta_ea': 25, 'lambda': 2, 'p_crossover': 0.8,
           'err_reduc': 1.0, 'fit_reduc': 0.1, 'pred_reset': False, 'subsumption': True},
}


def multiplexer(bits: str, address_bits: int) -> str:
    """Return the right answer to a multiplexer input."""
    return bits[address_bits + int(bits[:address_bits], 2)]


def engine_params(size: int, learner: str) -> Params:
    """Return the engine's parameters for ``learner`` ('GA' or 'no GA') on the ``size``-bit one."""
    return Params(**ENGINE, max_size=STORE[size], ga_period=0 if learner == 'no GA' else 1)


class Table:
    """Greedy lookup table: sample-average reward per (input, action); untried counts 0."""

    def __init__(self, seed):
        self.sums, self.counts = {}, {}
        self.rng = np.random.default_rng(seed)
        self.last = None

    def act(self, message):
        sums = self.sums.setdefault(message, np.zeros(2))
        counts = self.counts.setdefault(message, np.zeros(2))
        value = np.divide(sums, counts, out=np.zeros(2), where=counts > 0)
        best = np.flatnonzero(value == value.max())
        action = int(best[self.rng.integers(best.size)])
        self.last = message, action
        return str(action)

    def reinforce(self, reward):
        message, action = self.last
        self.sums[message][action] += reward
        self.counts[message][action] += 1


def run(size, learner, seed, steps):
    """Run one learner on one seed; return its final accuracy and first good window."""
    k = ADDRESS_BITS[size]
    inputs = np.random.default_rng([seed, size, 2]).integers(0, 2 ** size, steps)
    window = collections.deque(maxlen=WINDOW)
    right, first, system = 0, None, None
    if learner == 'xcsf':
        xcs = xcsf.XCS(x_dim=size, y_dim=1, n_actions=2, omp_num_threads=1,
                       random_state=seed, max_trials=1, perf_trials=1000,
                       pop_size=STORE[size], **XCS_PARAMS)
    elif learner == 'table':
        system = Table([seed, size, 3])
    else:
        system = ClassifierSystem(size, 1, engine_params(size, learner), seed=[seed, size, 1])
    start = time.perf_counter()
    for step in range(steps):
        bits = format(int(inputs[step]), f'0{size}b')
        answer = multiplexer(bits, k)
        if learner == 'xcsf':
            explore = step % 2 == 0
            xcs.init_trial()
            xcs.init_step()
            ok = str(xcs.decision(np.array([float(c) for c in bits]), explore)) == answer
            xcs.update(1000.0 if ok else 0.0, True)
            xcs.end_step()
            xcs.end_trial()
            if explore:
                continue
        else:
            action = system.act(bits)
            ok = action == answer
            if action is not None:
                system.reinforce(3.0 if ok else -20.0)
        if len(window) == WINDOW:
            right -= window[0]
        window.append(ok)
        right += ok
        if first is None and len(window) == WINDOW and right >= GOOD * WINDOW:
            first = step + 1
    rules = system.size if isinstance(system, ClassifierSystem) else None
    return {'bits': size, 'learner': learner, 'seed': seed, 'steps': steps,
            'final_accuracy': right / len(window), 'first_good_window': first, 'rules': rules,
            'steps_per_second': steps / (time.perf_counter() - start)}


def median_iqr(values, digits=3):
    """Return 'median [q1-q3]' (None counts as never; 'never' when the median is)."""
    got = [np.inf if v is None else v for v in values]
    q1, med, q3 = np.percentile(got, [25, 50, 75], method='nearest')

    def text(v):
        return 'never' if not np.isfinite(v) else (f'{v:.{digits}f}' if digits else f'{v:.0f}')
    return f'{text(med)} [{text(q1)}-{text(q3)}]'


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--sizes', type=int, nargs='+', default=[20, 11],
                        choices=sorted(ADDRESS_BITS))
    parser.add_argument('--steps20', type=int, default=100000)
    parser.add_argument('--steps11', type=int, default=30000)
    parser.add_argument('--steps6', type=int, default=10000)
    parser.add_argument('--learners', nargs='+', default=list(LEARNERS), choices=LEARNERS)
    parser.add_argument('--json', metavar='PATH')
    args = parser.parse_args(argv)
    learners = [n for n in args.learners if n != 'xcsf' or xcsf is not None]
    if len(learners) < len(args.learners):
        print('xcsf: skipped, the xcsf package is not importable')
    print(f'bench_multiplexer: {args.seeds} seeds, +3 / -20, online accuracy over the last '
          f'{WINDOW} responses; engine: default with {ENGINE} and max_size '
          f'{", ".join(f"{STORE[s]} ({s}-bit)" for s in args.sizes)}', flush=True)
    results = []
    start = time.perf_counter()
    for size in args.sizes:
        steps = getattr(args, f'steps{size}')
        for learner in learners:
            for seed in range(args.seeds):
                results.append(run(size, learner, seed, steps))
                r = results[-1]
                print(f'  {size}-bit {learner} seed {seed}: final {r["final_accuracy"]:.3f}, '
                      f'first 99% window {r["first_good_window"]}, rules {r["rules"]}, '
                      f'{r["steps_per_second"]:.0f} steps/s', flush=True)
    wall = time.perf_counter() - start
    head = (f'{"mux":>4} {"steps":>7} {"learner":<6} | {"final accuracy":<21} | '
            f'{"first 99% window at":<23} | {"rules":>5} | {"steps/s":>7}')
    print()
    print(head)
    print('-' * len(head))
    for size in args.sizes:
        for learner in learners:
            rs = [r for r in results if r['bits'] == size and r['learner'] == learner]
            rules = [r['rules'] for r in rs if r['rules'] is not None]
            print(f'{size:>4} {rs[0]["steps"]:>7} {learner:<6} | '
                  f'{median_iqr([r["final_accuracy"] for r in rs]):<21} | '
                  f'{median_iqr([r["first_good_window"] for r in rs], 0):<23} | '
                  f'{f"{np.median(rules):.0f}" if rules else "-":>5} | '
                  f'{np.median([r["steps_per_second"] for r in rs]):>7.0f}')
    print(f'\n(median [IQR] over {args.seeds} seeds; xcsf: steps are its explore and exploit '
          f'trials, responses its exploit trials; {len(results)} runs in {wall:.0f} s)')
    for line in targets(results, args.sizes):
        print(line)
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'window': WINDOW, 'engine': ENGINE, 'store': STORE,
                       'xcs_params': XCS_PARAMS, 'results': results}, f, indent=1)
        print(f'results: {args.json}')
    return 0


def targets(results, sizes):
    """Return the lines of the multiplexer targets."""
    def med(size, learner, key):
        values = [np.inf if r[key] is None else r[key] for r in results
                  if r['bits'] == size and r['learner'] == learner]
        return float(np.median(values)) if values else None

    lines = []
    if 20 in sizes and med(20, 'GA', 'final_accuracy') is not None:
        ga = med(20, 'GA', 'final_accuracy')
        lines.append(f'20-bit: GA {ga:.3f} >= 0.99: ' + ('met' if ga >= 0.99 else 'MISSED')
                     + ''.join(f'; {n} {med(20, n, "final_accuracy"):.3f}'
                               for n in ('no GA', 'table')
                               if med(20, n, 'final_accuracy') is not None))
    if 11 in sizes and med(11, 'GA', 'first_good_window') is not None \
            and med(11, 'no GA', 'first_good_window') is not None:
        a, b = med(11, 'GA', 'first_good_window'), med(11, 'no GA', 'first_good_window')
        lines.append(f'11-bit: first 99% window, GA {a:g} <= no GA {b:g}: '
                     + ('met' if a <= b else 'MISSED'))
    return lines


if __name__ == '__main__':
    sys.exit(main())
