#!/usr/bin/env python3
"""
Engine benchmark: the classifier system alone on the 6- and 11-bit Boolean multiplexers.

A multiplexer's input is ``k`` address bits then ``2**k`` data bits; the right answer is the data
bit the address points at. Every step a uniformly random input goes to
``ClassifierSystem.act``; the answer earns ``--reward`` when right and ``--punishment`` when
wrong (no match, covering off, counts as wrong and earns nothing). Accuracy is measured online:
the proportion right over the last 1,000 responses (the engine explores as it learns, through
its bid noise, covering and the GA). For each parameter set the table shows the accuracy at
10,000 and 50,000 steps and the first step at which the window is 100% (or ``never``), over
``--seeds`` seeds.

  scripts/bench_multiplexer.py [--quick] [--seeds 3] [--steps 50000] [--json PATH]

Run it with a venv's python, e.g. ``.venv/kilted/bin/python scripts/bench_multiplexer.py``.
"""

import collections
import multiprocessing
import statistics
import sys
import time

import benchlib
import numpy as np
from rmlgs_ros.core.classifier import ClassifierSystem, Params

WINDOW = 1000
CHECKPOINTS = (10000, 50000)
# Parameter sets: the engine's defaults (as the RMLGS nodes use them), then sets that let it
# generalise: '#' in covering conditions, a larger store, a specificity term in the bid.
PARAM_SETS = {
    'defaults': {},
    'general': {'cover_p_hash': 0.33, 'max_size': 800, 'initial_size': 0},
    'general+bid2': {'cover_p_hash': 0.33, 'max_size': 800, 'initial_size': 0,
                     'bid1': 0.5, 'bid2': 0.1},
    'general, no GA': {'cover_p_hash': 0.33, 'max_size': 800, 'initial_size': 0,
                       'ga_period': 0},
}
PROBLEMS = {6: 2, 11: 3}  # bits -> address bits


def multiplexer(bits: str, address_bits: int) -> str:
    """Return the right answer to a multiplexer input."""
    return bits[address_bits + int(bits[:address_bits], 2)]


def run(job):
    """Run one (problem, parameter set, seed); return its accuracy curve's key points."""
    size, name, overrides, seed, steps, reward, punishment = job
    k = PROBLEMS[size]
    params = Params.from_dict({**Params().to_dict(), **overrides})
    system = ClassifierSystem(size, 1, params, seed=[seed, size, 1])
    rng = np.random.default_rng([seed, size, 2])
    inputs = rng.integers(0, 2 ** size, steps)
    window = collections.deque(maxlen=WINDOW)
    right = 0
    at, first = {}, None
    start = time.perf_counter()
    for step in range(steps):
        bits = format(int(inputs[step]), f'0{size}b')
        action = system.act(bits)
        ok = action == multiplexer(bits, k)
        if action is not None:
            system.reinforce(reward if ok else punishment)
        if len(window) == WINDOW:
            right -= window[0]
        window.append(ok)
        right += ok
        if len(window) == WINDOW:
            if first is None and right == WINDOW:
                first = step + 1
            if step + 1 in CHECKPOINTS:
                at[step + 1] = right / WINDOW
    elapsed = time.perf_counter() - start
    return {'bits': size, 'params': name, 'seed': seed, 'steps': steps,
            'accuracy_at': {str(c): at.get(c) for c in CHECKPOINTS},
            'final_accuracy': right / len(window), 'first_perfect_window': first,
            'rules': system.size, 'counters': dict(system.counters),
            'steps_per_second': steps / elapsed}


def fmt(value):
    return '-' if value is None else f'{value:.3f}'


def main(argv=None):
    """Run the benchmark."""
    parser = benchlib.Arguments(__doc__, quick={'seeds': 1, 'steps': 10000})
    parser.add_argument('--seeds', type=int, default=3)
    parser.add_argument('--steps', type=int, default=50000)
    parser.add_argument('--reward', type=float, default=3.0)
    parser.add_argument('--punishment', type=float, default=-20.0)
    parser.add_argument('--params', nargs='+', choices=sorted(PARAM_SETS),
                        default=list(PARAM_SETS))
    parser.add_argument('--workers', type=int, default=2)
    args = parser.parse_args(argv)
    jobs = [(size, name, PARAM_SETS[name], seed, args.steps, args.reward, args.punishment)
            for size in PROBLEMS for name in args.params for seed in range(args.seeds)]
    print(f'bench_multiplexer: ClassifierSystem alone, {args.seeds} seeds x {args.steps} steps, '
          f'reward {args.reward:+g} / punishment {args.punishment:+g}, online accuracy over the '
          f'last {WINDOW} responses')
    shown = ('max_size', 'initial_size', 'cover_p_hash', 'p_hash', 'bid1', 'bid2', 'c_bid',
             'sigma_bid', 'tax_life', 'tax_bid', 'ga_period', 'ga_fraction', 'p_mutation',
             'replacement')
    for name in args.params:
        values = {**Params().to_dict(), **PARAM_SETS[name]}
        print(f'  params {name}: the engine defaults'
              + ''.join(f', {k}={v}' for k, v in PARAM_SETS[name].items())
              + '; in effect: ' + ' '.join(f'{k}={values[k]}' for k in shown))
    start = time.perf_counter()
    with multiprocessing.Pool(args.workers) as pool:
        results = pool.map(run, jobs, chunksize=1)
    wall = time.perf_counter() - start
    print()
    accs = ' '.join(f'{"acc@" + str(c // 1000) + "k":>9}' for c in CHECKPOINTS)
    head = (f'{"mux":>4} {"params":<13} | {accs} | {"first 100% window (per seed)":<34} | '
            f'{"rules":>5} | {"steps/s":>7}')
    print(head)
    print('-' * len(head))
    for size in PROBLEMS:
        for name in args.params:
            rs = [r for r in results if r['bits'] == size and r['params'] == name]
            accs = []
            for c in CHECKPOINTS:
                vals = [r['accuracy_at'][str(c)] for r in rs if r['accuracy_at'][str(c)]
                        is not None]
                accs.append(fmt(statistics.mean(vals)) if vals else '-')
            firsts = ', '.join('never' if r['first_perfect_window'] is None
                               else str(r['first_perfect_window']) for r in rs)
            rules = statistics.mean(r['rules'] for r in rs)
            rate = statistics.median(r['steps_per_second'] for r in rs)
            print(f'{size:>4} {name:<13} | ' + ' '.join(f'{a:>9}' for a in accs)
                  + f' | {firsts:<34} | {rules:>5.0f} | {rate:>7.0f}')
    print(f'\n(acc@n: mean over seeds of the proportion right in responses n-{WINDOW + 1}..n; '
          f'{len(results)} runs in {wall:.0f} s wall)')
    benchlib.write_json(args.json, {'window': WINDOW, 'reward': args.reward,
                                    'punishment': args.punishment,
                                    'param_sets': {n: PARAM_SETS[n] for n in args.params},
                                    'results': results})
    return 0


if __name__ == '__main__':
    sys.exit(main())
