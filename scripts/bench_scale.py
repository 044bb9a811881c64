#!/usr/bin/env python3
"""
Scale benchmark: steps per second and peak memory as the stores grow and as runs share a machine.

Every LCS starts full (``initial_size = max_size = n``, n from 100 to 100,000); env types 1 and 3
run in the pure core and in-process (the supervisor ``--in-process``), in turn ``--repeats``
times; one checkpoint of a full store, JSON and arrays; then 1, 2 and 4 supervised runs at once
(``--runs``). Peak memory: ``ru_maxrss`` of the pure core's process, or the sum of the VmHWM of a
supervised run's processes (docs/results.md).

  scripts/bench_scale.py [--quick] [--sizes 100 1000 10000 100000] [--runs 1 2 4] [--steps 3000]
                         [--repeats 3] [--supervisor-args ARGS] [--json PATH]
"""

import concurrent.futures
import multiprocessing
import os
import resource
import statistics
import sys
import tempfile
import time

import benchlib
from rmlgs_ros.core.classifier import ClassifierSystem, Params
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.roles import SPECS
from rmlgs_ros.core.world import WorldConfig

ENV_TYPES = (1, 3)
TIMEOUT = 900.0  # seconds for one supervised run


def steps_for(n: int, steps: int) -> int:
    """Fewer steps for the largest stores, so each point takes seconds, not minutes."""
    return max(min(steps, 1000), steps // max(1, n // 10000))


def pure_run(n: int, env_type: int, steps: int, seed: int):
    """Run the pure core with full stores of ``n`` rules; return (steps/s, P, sizes, peak MB)."""
    experiment = Experiment(WorldConfig(env_type=env_type), params={
        name: Params(initial_size=n, max_size=n) for name in SPECS}, seed=seed)
    start = time.perf_counter()
    summary = experiment.run(steps)
    return (steps / (time.perf_counter() - start), summary['performance']['system']['cumulative'],
            {name: lcs.system.size for name, lcs in experiment.lcs.items()},
            resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)


def pure_point(n: int, env_type: int, steps: int, seed: int):
    """Return :func:`pure_run` run in a process of its own."""
    with multiprocessing.get_context('spawn').Pool(1) as pool:
        return pool.apply(pure_run, (n, env_type, steps, seed))


def supervised(steps: int, env_type: int, seed: int, extra, lcs=None):
    """Run the supervisor once (``--isolated``, ``extra``); return (steps/s, peak MB)."""
    peaks = benchlib.Peaks()
    rate = benchlib.supervisor_run(steps, env_type, seed, TIMEOUT, extra, lcs, poll=peaks)
    return rate, peaks.mb


def at_once(count: int, steps: int, seed: int, extra):
    """Run ``count`` supervised runs at once (seeds ``seed``...); return those that ended well."""
    def one(i):
        try:
            return supervised(steps, 1, seed + i, extra)
        except RuntimeError as e:  # a failed run is said and left out
            lines = str(e).splitlines()
            print(f'  run {i + 1} of {count} failed: '
                  f'{next((x for x in lines if x.startswith("error:")), lines[0])}', flush=True)
            return None
    with concurrent.futures.ThreadPoolExecutor(count) as pool:
        return [r for r in pool.map(one, range(count)) if r]


def by_rules(args, extra) -> list:
    """
    Measure the pure core and the nodes in one process at each store size; print each.

    The two take turns (``--repeats`` times), so a change of the machine's load between them
    moves both; the ratio is the median of each turn's in-process / pure.
    """
    rows = []
    for n in args.sizes:
        for env_type in ENV_TYPES:
            steps, lcs = steps_for(n, args.steps), {'initial_size': n, 'max_size': n}
            pure, nodes = [], []
            for _ in range(args.repeats):
                pure.append(pure_point(n, env_type, steps, args.seed))
                nodes.append(supervised(steps, env_type, args.seed, ['--in-process', *extra],
                                        lcs))
            rates = [p[0] for p in pure]
            row = {'rules': n, 'env_type': env_type, 'robots': 1 if env_type < 3 else 3,
                   'steps': steps, 'pure': statistics.median(rates), 'pure_runs': rates,
                   'pure_mb': max(p[3] for p in pure), 'system_P': pure[0][1],
                   'store_sizes_at_end': pure[0][2],
                   'in_process': statistics.median(r for r, _ in nodes),
                   'in_process_runs': [r for r, _ in nodes],
                   'in_process_mb': max(mb for _, mb in nodes),
                   'ratio': statistics.median(r / p for (r, _), p in zip(nodes, rates))}
            rows.append(row)
            print(f'  n={n} env {env_type}: pure {row["pure"]:.0f} steps/s, '
                  f'{row["pure_mb"]:.0f} MB; in-process {row["in_process"]:.0f} steps/s, '
                  f'{row["in_process_mb"]:.0f} MB; in-process / pure {row["ratio"]:.2f}',
                  flush=True)
    return rows


def checkpoint_costs(sizes) -> list:
    """Time one checkpoint of a full store of each size, as JSON and as arrays in turn."""
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for n in sizes:
            system = ClassifierSystem(16, 4, Params(initial_size=n, max_size=n), seed=0)
            ms = {False: [], True: []}
            for _ in range(7):
                for binary, times in ms.items():
                    start = time.perf_counter()
                    system.save(os.path.join(folder, 'lcs.json'), {'last_step': 0}, fsync=False,
                                keep_previous=True, binary=binary)
                    times.append((time.perf_counter() - start) * 1e3)
            rows.append({'rules': n, 'json_ms': statistics.median(ms[False]),
                         'npz_ms': statistics.median(ms[True])})
            print(f'  n={n} one checkpoint: JSON {rows[-1]["json_ms"]:.1f} ms, .npz '
                  f'{rows[-1]["npz_ms"]:.1f} ms', flush=True)
    return rows


def print_tables(rules: list, runs: list) -> None:
    """Print the tables (those with rows): against the rules per LCS, against concurrent runs."""
    if rules:
        print('\nrules per LCS | robots | steps | pure steps/s | pure peak MB | in-process '
              'steps/s | in-process peak MB | in-process / pure', *(
                  f'{r["rules"]:>13} | {r["robots"]:>6} | {r["steps"]:>5} | {r["pure"]:>12.0f} | '
                  f'{r["pure_mb"]:>12.0f} | {r["in_process"]:>18.0f} | '
                  f'{r["in_process_mb"]:>18.0f} | {r["ratio"]:>17.2f}' for r in rules),
              '(the medians of the repeats, pure and in-process in turn; the peaks of their '
              'processes; the stores start full, removals shrink them: --json has their sizes)',
              sep='\n')
    if runs:
        print('\nconcurrent runs | ended | steps | steps/s per run (median) | steps/s, all runs '
              '| peak MB per run (median) | peak MB, all runs', *(
                  f'{r["runs"]:>15} | {r["ended"]:>5} | {r["steps"]:>5} | {r["per_run"]:>24.0f} | '
                  f'{r["total"]:>17.0f} | {r["mb_per_run"]:>24.0f} | {r["mb_total"]:>17.0f}'
                  for r in runs),
              '(supervised runs, --isolated, node processes, env 1, the default stores; of the '
              "runs that ended; peak MB: the sum of the processes' peaks)", sep='\n')


def main(argv=None):
    """Run the benchmark."""
    parser = benchlib.Arguments(__doc__, quick={'sizes': [100, 10000], 'runs': [2],
                                                'steps': 300, 'repeats': 1}, supervisor=True)
    parser.add_argument('--sizes', type=int, nargs='*', default=[100, 1000, 10000, 100000],
                        help='rules per LCS (none: leave this part out)')
    parser.add_argument('--runs', type=int, nargs='*', default=[1, 2, 4],
                        help='numbers of concurrent supervised runs (none: leave them out)')
    parser.add_argument('--steps', type=int, default=3000,
                        help='steps per point (above 10,000 rules: steps / (n / 10,000), '
                        'at least 1000)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    info, extra = benchlib.machine(), args.supervisor_args
    benchlib.announce('bench_scale', info, f'; initial_size = max_size = n for every LCS; '
                      f'pure core and in-process: median of {args.repeats} runs in turn'
                      + (f'; supervisor {" ".join(extra)}' if extra else ''))
    started = time.monotonic()
    rules, checkpoints = by_rules(args, extra), checkpoint_costs(args.sizes)
    runs = []
    for count in args.runs:
        ended = at_once(count, args.steps, args.seed, extra)
        results = ended or [(0.0, 0.0)]
        runs.append({'runs': count, 'steps': args.steps, 'ended': len(ended),
                     'per_run': statistics.median(r[0] for r in results),
                     'total': sum(r[0] for r in results),
                     'mb_per_run': statistics.median(r[1] for r in results),
                     'mb_total': sum(r[1] for r in results), 'results': results})
        print(f'  {count} concurrent runs, {len(ended)} ended: {runs[-1]["per_run"]:.0f} '
              'steps/s each', flush=True)
    print_tables(rules, runs)
    print(f'({time.monotonic() - started:.0f} s)')
    benchlib.write_json(args.json, {'machine': info, 'supervisor_args': extra,
                                    'rules': rules, 'checkpoints': checkpoints,
                                    'concurrent': runs})
    return 0


if __name__ == '__main__':
    sys.exit(main())
