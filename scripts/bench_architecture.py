#!/usr/bin/env python3
"""
Architecture benchmark: the two-level hierarchy against one flat LCS, schedules and credit.

On the same world seeds, each variant (the paper's hierarchy, the flat LCS, the modular
schedule, the bucket brigade) runs in the pure core (``sweep.run_one``); the measure common to
all is the system's proportion correct.

  scripts/bench_architecture.py [--quick] [--seeds 10] [--steps 20000] [--workers 1]
                                [--json PATH]
"""

import os
import platform
import statistics
import sys
import time

import benchlib
from rmlgs_ros import sweep
from rmlgs_ros.core.world import ENV_TYPES

VARIANTS = {
    'hierarchy': ('hierarchy', 'holistic', 'immediate'),
    'flat': ('flat', 'holistic', 'immediate'),
    'modular': ('hierarchy', 'modular', 'immediate'),
    'bucket_brigade': ('hierarchy', 'holistic', 'bucket_brigade'),
}
DEFINITION = (
    'mistakes: steps whose system response was wrong (over the whole run). first perfect: the '
    'step at which the first block of 50 system responses that were all correct completed '
    '("never": count of seeds with none). P@n: correct / steps over the first n steps. catch: '
    'caught / ended episodes. rules: rules in the store(s) at the end (all LCSs). us/step: the '
    "pure core loop's time per step. Each cell: median over seeds [min-max].")


def median_span(values, spec='.0f'):
    """Return 'median [min-max]' of the known values, and how many are missing."""
    got = [v for v in values if v is not None]
    if not got:
        return 'never'
    text = f'{format(statistics.median(got), spec)} [{format(min(got), spec)}-' \
        f'{format(max(got), spec)}]'
    if len(got) < len(values):
        text += f' never {len(values) - len(got)}'
    return text


def table(runs, env_types, variants, steps):
    """Return the lines of the printed table: a row for each env type and variant."""
    points = [c for c in sweep.CHECKPOINTS if c <= steps]
    columns = ['mistakes', 'first perfect', *(f'P@{c // 1000}k' for c in points), 'catch',
               'rules', 'us/step']
    widths = [19, 24, *([19] * len(points)), 19, 15, 13]
    head = f'{"env":>3} {"variant":<15}' + ''.join(f' | {c:<{w}}' for c, w in zip(columns,
                                                                                  widths))
    lines = [head, '-' * len(head)]
    for env in env_types:
        for name in variants:
            rs = [r for r in runs if r['env_type'] == env and r['variant'] == name]
            cells = [median_span([r['mistakes']['system'] for r in rs]),
                     median_span([r['first_perfect_block']['system'] for r in rs]),
                     *(median_span([r['P_at'].get(str(c), {}).get('system') for r in rs],
                                   '.3f') for c in points),
                     median_span([r['catch_rate'] for r in rs], '.3f'),
                     median_span([sum(r['rules'].values()) for r in rs]),
                     median_span([1e6 * r['seconds'] / r['steps'] for r in rs])]
            lines.append(f'{env:>3} {name:<15}' + ''.join(
                f' | {c:<{w}}' for c, w in zip(cells, widths)))
    return lines


def paired(runs, env_types, a, b):
    """Return lines comparing variants ``a`` and ``b`` seed by seed (the same world seeds)."""
    lines = []
    for env in env_types:
        pairs = {}
        for r in runs:
            if r['env_type'] == env and r['variant'] in (a, b):
                pairs.setdefault(r['seed'], {})[r['variant']] = r
        pairs = [p for p in pairs.values() if len(p) == 2]
        fewer = sum(p[a]['mistakes']['system'] < p[b]['mistakes']['system'] for p in pairs)
        ratio = statistics.median(p[b]['mistakes']['system'] / max(1, p[a]['mistakes']['system'])
                                  for p in pairs)
        first = [(p[a]['first_perfect_block']['system'], p[b]['first_perfect_block']['system'])
                 for p in pairs]
        earlier = sum(x is not None and (y is None or x < y) for x, y in first)
        known = [y / x for x, y in first if x and y]
        lines.append(
            f'  env {env}: {a} made fewer mistakes than {b} in {fewer}/{len(pairs)} seeds '
            f'(median ratio {b}/{a} {ratio:.2f}); its first perfect block came earlier in '
            f'{earlier}/{len(pairs)} (median ratio {b}/{a} '
            f'{statistics.median(known) if known else float("nan"):.2f})')
    return lines


def main(argv=None):
    """Run the benchmark."""
    parser = benchlib.Arguments(__doc__, quick={'seeds': 2, 'steps': 2000})
    parser.add_argument('--seeds', type=int, default=10, help='seeds per environment type')
    parser.add_argument('--steps', type=int, default=20000, help='steps per run')
    parser.add_argument('--env-types', type=int, nargs='+', default=sorted(ENV_TYPES))
    parser.add_argument('--variants', nargs='+', default=list(VARIANTS), choices=list(VARIANTS))
    parser.add_argument('--pretrain-steps', type=int, default=1000,
                        help='modular: steps LCS-1 and LCS-2 learn before they freeze')
    parser.add_argument('--workers', type=int, default=1, help='processes (default 1)')
    args = parser.parse_args(argv)
    seeds = range(args.seeds)
    params = sweep.read_params_sets(None)
    jobs, names = [], []
    for name in args.variants:
        for job in sweep.make_jobs(None, args.env_types, seeds, args.steps, [VARIANTS[name]],
                                   params, args.pretrain_steps):
            jobs.append(job)
            names.append(name)
    print(f'bench_architecture: {len(args.variants)} variants x {len(args.env_types)} env types '
          f'x {args.seeds} seeds x {args.steps} steps, pure core, {args.workers} workers '
          f'(python {platform.python_version()}, {os.cpu_count()} CPUs); modular pre-training '
          f'{args.pretrain_steps} steps', flush=True)
    start = time.perf_counter()
    runs = sweep.run_jobs(jobs, args.workers, progress=True)
    wall = time.perf_counter() - start
    for run, name in zip(runs, names):
        run['variant'] = name
    print('Definitions: ' + DEFINITION)
    print('', *table(runs, args.env_types, args.variants, args.steps), '',
          'Paired on the same world seeds (system mistakes, first perfect system block):',
          sep='\n')
    for other in ('flat', 'modular', 'bucket_brigade'):
        if 'hierarchy' in args.variants and other in args.variants:
            print('\n'.join(paired(runs, args.env_types, 'hierarchy', other)))
    print(f'\n{len(runs)} runs in {wall:.0f} s wall')
    benchlib.write_json(args.json, {'definition': DEFINITION, 'steps': args.steps,
                                    'seeds': list(seeds), 'env_types': args.env_types,
                                    'pretrain_steps': args.pretrain_steps, 'wall_s': wall,
                                    'runs': runs})
    return 0


if __name__ == '__main__':
    sys.exit(main())
