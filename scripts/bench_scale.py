#!/usr/bin/env python3
"""
Scale benchmark: steps per second as the rule stores grow, with one robot and with three.

Every LCS starts full: ``initial_size = max_size = n`` random rules, for n from 100 to 100,000
(the other engine parameters are the defaults). The pure core (``Experiment``) runs
``--steps`` steps of environment type 1 (one robot, fixed start) and 3 (three robots, fixed
starts) for each n; with ``--in-process`` the five nodes in one process (the supervisor with
``--in-process``, the stores' size in its parameter file) run too.

  scripts/bench_scale.py [--quick] [--sizes 100 1000 10000 100000] [--in-process] [--json PATH]

Run it with a venv's python, e.g. ``.venv/kilted/bin/python scripts/bench_scale.py``.
"""

import statistics
import sys
import time

import benchlib
from rmlgs_ros.core.classifier import Params
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.roles import SPECS
from rmlgs_ros.core.world import WorldConfig

ENV_TYPES = (1, 3)


def steps_for(n: int, steps: int) -> int:
    """Fewer steps for the largest stores, so each point takes seconds, not minutes."""
    return max(min(steps, 1000), steps // max(1, n // 10000))


def bench_pure(n: int, env_type: int, steps: int, seed: int):
    """Run the pure core with full stores of ``n`` rules; return (steps/s, system P, sizes)."""
    params = Params(initial_size=n, max_size=n)
    experiment = Experiment(WorldConfig(env_type=env_type),
                            params={name: params for name in SPECS}, seed=seed)
    start = time.perf_counter()
    summary = experiment.run(steps)
    rate = steps / (time.perf_counter() - start)
    sizes = {name: lcs.system.size for name, lcs in experiment.lcs.items()}
    return rate, summary['performance']['system']['cumulative'], sizes


def main(argv=None):
    """Run the benchmark."""
    parser = benchlib.Arguments(__doc__, quick={'sizes': [100, 10000], 'steps': 300,
                                                'repeats': 1}, supervisor=True)
    parser.add_argument('--sizes', type=int, nargs='+', default=[100, 1000, 10000, 100000])
    parser.add_argument('--steps', type=int, default=3000,
                        help='steps per point (above 10,000 rules: steps / (n / 10,000), '
                        'at least 1000)')
    parser.add_argument('--repeats', type=int, default=3)
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--in-process', action='store_true',
                        help='also run the five nodes in one process (the supervisor)')
    args = parser.parse_args(argv)
    info, extra = benchlib.machine(), args.supervisor_args
    benchlib.announce('bench_scale', info, f'; initial_size = max_size = n for every LCS; '
                      f'median of {args.repeats} runs'
                      + (f'; supervisor {" ".join(extra)}' if extra and args.in_process else ''))
    results = []
    for n in args.sizes:
        for env_type in ENV_TYPES:
            steps = steps_for(n, args.steps)
            runs = [bench_pure(n, env_type, steps, args.seed) for _ in range(args.repeats)]
            row = {'rules': n, 'env_type': env_type, 'robots': 1 if env_type < 3 else 3,
                   'steps': steps, 'pure': statistics.median(r[0] for r in runs),
                   'pure_runs': [r[0] for r in runs], 'system_P': runs[0][1],
                   'store_sizes_at_end': runs[0][2]}
            if args.in_process:
                lcs = {'initial_size': n, 'max_size': n}
                rates = [benchlib.supervisor_run(steps, env_type, args.seed, 600.0,
                                                 ['--in-process', *extra], lcs)
                         for _ in range(args.repeats)]
                row['in_process'] = statistics.median(rates)
                row['in_process_runs'] = rates
            results.append(row)
            print(f'  n={n} env {env_type}: pure {row["pure"]:.0f} steps/s'
                  + (f', in-process {row["in_process"]:.0f}' if args.in_process else ''),
                  flush=True)
    print()
    head = f'{"rules per LCS":>13} | {"steps":>5} | {"1 robot (env 1)":>16} | ' \
        f'{"3 robots (env 3)":>16}' + (f' | {"in-process env 1":>16} | '
                                       f'{"in-process env 3":>16}' if args.in_process else '')
    print(head + '   (steps/s)')
    print('-' * (len(head) + 12))
    for n in args.sizes:
        one, three = (next(r for r in results if r['rules'] == n and r['env_type'] == e)
                      for e in ENV_TYPES)
        line = f'{n:>13} | {one["steps"]:>5} | {one["pure"]:>16.0f} | {three["pure"]:>16.0f}'
        if args.in_process:
            line += f' | {one["in_process"]:>16.0f} | {three["in_process"]:>16.0f}'
        print(line)
    print('(pure core unless marked in-process; the stores stay full: covering and GA offspring'
          ' replace rules)')
    benchlib.write_json(args.json, {'machine': info, 'supervisor_args': extra,
                                    'results': results})
    return 0


if __name__ == '__main__':
    sys.exit(main())
