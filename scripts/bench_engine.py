#!/usr/bin/env python3
"""
Benchmark the classifier-system engine: cost of one cycle against the size of the rule store.

Stores of 100 to 100,000 rules, GA on and off, on random messages rewarded every cycle: the
median of ``--runs`` runs of about ``--seconds`` each. Exit 1 when a target fails: the cost of a
cycle grows no faster than the store, and a cycle with 10,000 rules takes less than 1 ms.

    scripts/bench_engine.py [--bits 16] [--runs 5] [--seconds 0.5] [--json PATH]
    scripts/bench_engine.py --profile 10000      # where the time goes, for one store size
"""

import cProfile
import os
import platform
import pstats
import statistics
import sys
import time

import benchlib
import numpy as np
from rmlgs_ros.core.classifier import ClassifierSystem, Params

SIZES = (100, 1000, 10000, 100000)
ACTION_BITS = 4
TARGET_US_AT_10000 = 1000.0


def make_system(size, bits, ga, seed):
    """Return a full store of ``size`` random rules, covering on, GA at its default or off."""
    values = {'initial_size': size, 'max_size': size, 'covering': True}
    if not ga:
        values['ga_period'] = 0
    return ClassifierSystem(bits, ACTION_BITS, Params(**values), seed=seed)


def messages(count, bits, seed):
    """Return ``count`` random messages of ``bits`` bits, made before the clock starts."""
    rows = np.random.default_rng(seed).integers(0, 2, (count, bits))
    return [''.join('1' if b else '0' for b in row) for row in rows]


def run(system, batch):
    """Run one cycle per message, each rewarded; return the elapsed seconds."""
    act, reinforce = system.act, system.reinforce
    start = time.perf_counter()
    for message in batch:
        action = act(message)
        reinforce(1.0 if action[0] == message[0] else -1.0)
    return time.perf_counter() - start


def calibrate(size, bits, seconds, ga_period):
    """
    Return a cycle count that takes about ``seconds`` with the GA on.

    The count is ``k * ga_period + 1``: the GA runs before cycles ga_period + 1, 2 * ga_period
    + 1, ..., so such a run holds exactly ``k`` generations, one per ``ga_period`` cycles.
    """
    k, elapsed = 1, 0.0
    while elapsed < 0.1:
        k *= 2
        system = make_system(size, bits, True, 12345)
        elapsed = run(system, messages(k * ga_period + 1, bits, 54321))
    return max(2, int(round(seconds / elapsed * k))) * ga_period + 1


def measure(size, bits, ga, cycles, runs):
    """Return the result of ``runs`` runs of ``cycles`` cycles (a fresh system each run)."""
    times, sizes, ga_runs = [], [], []
    for i in range(runs):
        system = make_system(size, bits, ga, seed=i)
        batch = messages(cycles, bits, seed=1000 + i)
        times.append(run(system, batch))
        sizes.append(system.size)
        ga_runs.append(system.counters['ga_runs'])
    median = statistics.median(times)
    us = median / cycles * 1e6
    return {'size': size, 'ga': ga, 'cycles': cycles, 'runs': runs, 'seconds': times,
            'median_s': median, 'cycles_per_s': cycles / median, 'us_per_cycle': us,
            'ns_per_cycle_per_rule': us * 1000.0 / size, 'final_size_min': min(sizes),
            'ga_runs_per_run': ga_runs[0]}


def check_targets(results):
    """Return the target checks: growth no faster than the store, and 10,000 rules < 1 ms."""
    checks = []
    for ga in (True, False):
        rows = sorted((r for r in results if r['ga'] == ga), key=lambda r: r['size'])
        for a, b in zip(rows, rows[1:]):
            cost, store = b['us_per_cycle'] / a['us_per_cycle'], b['size'] / a['size']
            label = f'growth {a["size"]}->{b["size"]} (GA {"on" if ga else "off"})'
            checks.append({'target': label, 'value': cost, 'limit': store, 'ok': cost <= store})
        for r in rows:
            if r['size'] == 10000:
                checks.append({'target': f'10,000 rules < 1 ms/cycle (GA {"on" if ga else "off"})',
                               'value': r['us_per_cycle'], 'limit': TARGET_US_AT_10000,
                               'ok': r['us_per_cycle'] < TARGET_US_AT_10000})
    return checks


def print_table(results, checks, bits):
    """Print the results table, the GA's share and the target checks."""
    print(f'\nclassifier-system engine, {bits}-bit messages, {ACTION_BITS}-bit actions, '
          f'median of {results[0]["runs"]} runs\n')
    head = (f'{"rules":>8} {"GA":>3} {"cycles":>7} {"median s":>9} {"cycles/s":>10} '
            f'{"us/cycle":>9} {"ns/cycle/rule":>14} {"end size":>9} {"GA runs":>8}')
    print(head)
    print('-' * len(head))
    for r in results:
        print(f'{r["size"]:>8} {"on" if r["ga"] else "off":>3} {r["cycles"]:>7} '
              f'{r["median_s"]:>9.3f} {r["cycles_per_s"]:>10.0f} {r["us_per_cycle"]:>9.1f} '
              f'{r["ns_per_cycle_per_rule"]:>14.2f} {r["final_size_min"]:>9} '
              f'{r["ga_runs_per_run"]:>8}')
    print('(end size: the smallest store at the end of a run; punishment removes rules, and '
          'with the GA off only covering adds any)')
    print('\nGA share of a cycle (us/cycle with GA - without) / with:')
    by = {(r['size'], r['ga']): r for r in results}
    for size in sorted({r['size'] for r in results}):
        if (size, True) in by and (size, False) in by:
            on, off = by[size, True]['us_per_cycle'], by[size, False]['us_per_cycle']
            print(f'{size:>8} rules: {on - off:>8.1f} us of {on:>8.1f} us = '
                  f'{(on - off) / on:>6.1%}')
    print('\ntargets:')
    for c in checks:
        print(f'  {"PASS" if c["ok"] else "FAIL"}  {c["target"]}: {c["value"]:.2f} '
              f'(limit {c["limit"]:g})')


def profile(size, bits, ga, cycles):
    """Print where the time of ``cycles`` cycles goes (cProfile, the top functions)."""
    system = make_system(size, bits, ga, seed=0)
    batch = messages(cycles, bits, seed=1)
    profiler = cProfile.Profile()
    profiler.runcall(run, system, batch)
    print(f'\ncProfile: {size} rules, GA {"on" if ga else "off"}, {cycles} cycles')
    pstats.Stats(profiler).strip_dirs().sort_stats('tottime').print_stats(25)


def main(argv=None):
    """Run the benchmark; return 1 when a target fails."""
    parser = benchlib.Arguments(__doc__)
    parser.add_argument('--bits', type=int, default=16, help='message length (default 16)')
    parser.add_argument('--sizes', type=lambda s: [int(v) for v in s.split(',')],
                        default=list(SIZES), help='store sizes, comma separated')
    parser.add_argument('--runs', type=int, default=5, help='runs per size (median)')
    parser.add_argument('--seconds', type=float, default=0.5, help='about how long one run is')
    parser.add_argument('--profile', type=int, metavar='SIZE',
                        help='only profile one store size (GA on), and print the top functions')
    args = parser.parse_args(argv)
    ga_period = Params().ga_period or 100
    if args.profile:
        profile(args.profile, args.bits, True,
                calibrate(args.profile, args.bits, args.seconds, ga_period))
        return 0
    results = []
    for size in args.sizes:
        cycles = calibrate(size, args.bits, args.seconds, ga_period)
        for ga in (True, False):
            results.append(measure(size, args.bits, ga, cycles, args.runs))
            print(f'  {size} rules, GA {"on" if ga else "off"}: '
                  f'{results[-1]["us_per_cycle"]:.1f} us/cycle', file=sys.stderr)
    checks = check_targets(results)
    print_table(results, checks, args.bits)
    benchlib.write_json(args.json, {
        'bits': args.bits, 'action_bits': ACTION_BITS, 'ga_period': ga_period,
        'python': platform.python_version(), 'numpy': np.__version__,
        'machine': platform.machine(), 'cpus': os.cpu_count(), 'params': Params().to_dict(),
        'results': results, 'targets': checks, 'all_targets_ok': all(c['ok'] for c in checks)})
    return 0 if all(c['ok'] for c in checks) else 1


if __name__ == '__main__':
    sys.exit(main())
