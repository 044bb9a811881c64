#!/usr/bin/env python3
"""
Learning benchmark: how fast RMLGS learns, on every environment type, against two baselines.

The pure core (``rmlgs_ros.core.hierarchy.Experiment``: the same worlds, engines and trainer as
the ROS 2 nodes, which give records identical to it) runs ``--seeds`` seeds of each environment
type for ``--steps`` steps. On the same worlds (the same world seeds) two baseline controllers
run as long: a random one (LCS-C answers a random bit, the move is 4 random bits) and the
hand-written optimal one (switch = the emergency bit, move = the sensed direction).

  scripts/bench_learning.py [--quick] [--seeds 10] [--steps 20000] [--workers 2] [--json PATH]

Run it with a venv's python, e.g. ``.venv/kilted/bin/python scripts/bench_learning.py``.
"""

import argparse
import json
import multiprocessing
import os
import platform
import statistics
import sys
import time

import numpy as np
from rmlgs_ros.core.hierarchy import Experiment, route, SPECS, stream_seed
from rmlgs_ros.core.reinforcement import judge, ReinforcementProgram
from rmlgs_ros.core.world import ENV_TYPES, move_of, World, WorldConfig

LCS = tuple(SPECS)
LABEL = {'lcs_c': 'LCS-C', 'lcs_1': 'LCS-1', 'lcs_2': 'LCS-2', 'system': 'system'}
BLOCK = 50
STAY = 0.98          # every later block at least this (49 of 50)
TARGET_STEPS = 2000  # "learns within 2,000 steps"
TARGET_SEEDS = 0.9   # "in at least 9 of 10 seeds"
CHECKPOINTS = (1000, 5000, 20000)
DEFINITION = (
    f'learned step of an LCS: the run step at which that LCS completes a block of {BLOCK} of its '
    f'own responses that is all correct (a perfect last-fifty block) such that every later '
    f'completed block of it in the run is >= {STAY:.0%} correct; "never" if there is none. '
    f'An LCS "learns within {TARGET_STEPS} steps" when its learned step is < {TARGET_STEPS}. '
    'P@n: correct / responses of that LCS over the first n steps of the run. Catch rate: '
    'caught / ended episodes over the whole run; "late": over its last quarter.')


def learned_step(blocks):
    """Return the step of the first perfect block after which no block is below ``STAY``."""
    learned = None
    for end_step, value in reversed(blocks):
        if value < STAY:
            break
        if value == 1.0:
            learned = end_step
    return learned


class Tally:
    """Per-LCS responses, blocks and the cumulative proportion at the checkpoints."""

    def __init__(self, checkpoints):
        self.checkpoints = list(checkpoints)
        self.total = dict.fromkeys((*LCS, 'system'), 0)
        self.correct = dict.fromkeys((*LCS, 'system'), 0)
        self.block = dict.fromkeys(LCS, 0)
        self.blocks = {name: [] for name in LCS}
        self.at = {}
        self.episodes = []  # (end step, caught)

    def add(self, step, name, ok):
        self.total[name] += 1
        self.correct[name] += ok
        if name in self.block:
            self.block[name] += ok
            if self.total[name] % BLOCK == 0:
                self.blocks[name].append((step, self.block[name] / BLOCK))
                self.block[name] = 0

    def end_step(self, step):
        if step + 1 in self.checkpoints:
            self.at[step + 1] = {n: (self.correct[n] / self.total[n] if self.total[n] else None)
                                 for n in self.total}

    def result(self, steps):
        late = [caught for end, caught in self.episodes if end >= steps * 3 // 4]
        return {
            'P': {n: (self.correct[n] / self.total[n] if self.total[n] else None)
                  for n in self.total},
            'responses': dict(self.total),
            'P_at': {str(k): v for k, v in self.at.items()},
            'learned_step': {n: learned_step(self.blocks[n]) for n in LCS},
            'first_perfect_block': {n: next((s for s, v in self.blocks[n] if v == 1.0), None)
                                    for n in LCS},
            'blocks_below_after_first_perfect': {
                n: sum(v < STAY for s, v in self.blocks[n]
                       if s > next((s for s, v in self.blocks[n] if v == 1.0), steps))
                for n in LCS},
            'blocks': {n: len(self.blocks[n]) for n in LCS},
            'episodes': len(self.episodes),
            'catch_rate': (sum(c for _, c in self.episodes) / len(self.episodes)
                           if self.episodes else None),
            'late_catch_rate': sum(late) / len(late) if late else None,
        }


def run_rmlgs(env_type, seed, steps, checkpoints):
    """Run the learning system; return its tally."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed)
    tally = Tally(checkpoints)
    for _ in range(steps):
        r = experiment.step()
        tally.add(r['step'], 'lcs_c', r['lcs_c_correct'])
        tally.add(r['step'], r['lcs'], r['lcs_correct'])
        tally.add(r['step'], 'system', r['lcs_c_correct'] and r['lcs_correct'])
        if 'outcome' in r:
            tally.episodes.append((r['step'], r['outcome'] == 'caught'))
        tally.end_step(r['step'])
    return tally.result(steps)


def run_controller(env_type, seed, steps, checkpoints, kind):
    """Run a fixed controller (``random`` or ``optimal``) on the same world seed."""
    world = World(WorldConfig(env_type=env_type), stream_seed(seed, 'world'))
    program = ReinforcementProgram()
    rng = np.random.default_rng(stream_seed(seed, 'random_controller'))
    tally = Tally(checkpoints)
    for step in range(steps):
        observation = world.observation()
        if kind == 'optimal':
            decision, action = observation[0], observation[1:]
        else:
            decision = str(int(rng.integers(2)))
            action = format(int(rng.integers(16)), '04b')
        lcs = route(decision)
        ok_c = judge('lcs_c', observation, decision)
        ok_x = judge(lcs, observation, action)
        program.score(ok_c, lcs, ok_x)
        tally.add(step, 'lcs_c', ok_c)
        tally.add(step, lcs, ok_x)
        tally.add(step, 'system', ok_c and ok_x)
        result = world.apply(move_of(action), SPECS[lcs].cells)
        if result.outcome:
            tally.episodes.append((step, result.outcome == 'caught'))
        tally.end_step(step)
    return tally.result(steps)


def one_run(job):
    """Run RMLGS and both baselines on one (environment type, seed)."""
    env_type, seed, steps, checkpoints = job
    start = time.perf_counter()
    rmlgs = run_rmlgs(env_type, seed, steps, checkpoints)
    elapsed = time.perf_counter() - start
    return {'env_type': env_type, 'seed': seed, 'steps': steps, 'rmlgs': rmlgs,
            'rmlgs_steps_per_second': steps / elapsed,
            'random': run_controller(env_type, seed, steps, checkpoints, 'random'),
            'optimal': run_controller(env_type, seed, steps, checkpoints, 'optimal')}


def fmt(value, spec='.3f'):
    return '-' if value is None else format(value, spec)


def _mean(values):
    values = [v for v in values if v is not None]
    return statistics.mean(values) if values else None


def summarise(runs, env_types, seeds, steps, checkpoints):
    """Return the printed tables (a list of lines), whether the target holds, and per env."""
    lines = []
    by_env = {e: [r for r in runs if r['env_type'] == e] for e in env_types}
    lines.append(f'Learned step per LCS over {len(seeds)} seeds: median [min-max] of the seeds '
                 f'that learned, n = seeds that learned within {TARGET_STEPS} steps')
    head = f'{"env":>3} ' + ''.join(f'| {LABEL[n]:<25} ' for n in LCS) + \
        f'| all 3 within {TARGET_STEPS}'
    lines += [head, '-' * len(head)]
    verdict, misses = {}, []
    for e, rs in by_env.items():
        row = f'{e:>3} '
        for n in LCS:
            values = [r['rmlgs']['learned_step'][n] for r in rs]
            got = [v for v in values if v is not None]
            within = sum(v is not None and v < TARGET_STEPS for v in values)
            span = f'{int(statistics.median(got))} [{min(got)}-{max(got)}]' if got else 'never'
            row += f'| {span:<19} n={within:<3} '
            misses += [f'env {e} seed {r["seed"]} {LABEL[n]}: {fmt(v, "d")}'
                       for r, v in zip(rs, values) if v is None or v >= TARGET_STEPS]
        verdict[e] = sum(all(r['rmlgs']['learned_step'][n] is not None
                             and r['rmlgs']['learned_step'][n] < TARGET_STEPS for n in LCS)
                         for r in rs)
        lines.append(row + f'| {verdict[e]}/{len(rs)}')
    if 0 < len(misses) <= 12:
        lines.append('  beyond the target: ' + '; '.join(misses))
    elif misses:
        lines.append(f'  {len(misses)} (run, LCS) pairs beyond the target (--json lists them)')
    lines.append('')
    lines.append(f'First perfect block (median step over seeds; never = count of seeds with '
                 f'none) and blocks below {STAY:.0%} after it (mean per run, of the blocks)')
    head = f'{"env":>3} ' + ''.join(f'| {LABEL[n]:<26} ' for n in LCS)
    lines += [head, '-' * len(head)]
    for e, rs in by_env.items():
        row = f'{e:>3} '
        for n in LCS:
            first = [r['rmlgs']['first_perfect_block'][n] for r in rs]
            got = [v for v in first if v is not None]
            below = _mean(r['rmlgs']['blocks_below_after_first_perfect'][n] for r in rs)
            blocks = _mean(r['rmlgs']['blocks'][n] for r in rs)
            text = f'{int(statistics.median(got)) if got else "never":>5}' + \
                (f' (never {len(first) - len(got)})' if len(got) < len(first) else '') + \
                f', {below:.1f} of {blocks:.0f}'
            row += f'| {text:<26} '
        lines.append(row)
    lines.append('')
    points = [c for c in checkpoints if c <= steps]
    names = (*LCS, 'system')
    lines.append('Cumulative P (mean over seeds) at ' + ', '.join(str(c) for c in points)
                 + ' steps; catch rate (mean; late = last quarter of the run); the baselines '
                 'run on the same world seeds')
    width = 7 * len(points) - 1
    sub = ' '.join(f'{"@" + str(c // 1000) + "k":>6}' for c in points)
    head = f'{"env":>3} {"controller":<10} ' + ''.join(
        f'| {LABEL[n]:^{width}} ' for n in names) + '| catch   late'
    lines += [head, f'{"":>3} {"":<10} ' + ''.join(f'| {sub} ' for _ in names) + '|',
              '-' * len(head)]
    for e, rs in by_env.items():
        for kind in ('rmlgs', 'random', 'optimal'):
            row = f'{e:>3} {kind:<10} '
            for n in names:
                row += '| ' + ' '.join(
                    f'{fmt(_mean(r[kind]["P_at"].get(str(c), {}).get(n) for r in rs)):>6}'
                    for c in points) + ' '
            row += f'| {fmt(_mean(r[kind]["catch_rate"] for r in rs)):>5} ' \
                   f'{fmt(_mean(r[kind]["late_catch_rate"] for r in rs)):>6}'
            lines.append(row)
    need = int(np.ceil(TARGET_SEEDS * len(seeds)))
    holds = all(v >= need for v in verdict.values())
    lines.append('')
    lines.append(f'Target "every LCS learns within {TARGET_STEPS} steps on every environment '
                 f'type in at least {need} of {len(seeds)} seeds": '
                 + ('HOLDS' if holds else 'DOES NOT HOLD') + ' ('
                 + ', '.join(f'env {e}: {v}/{len(seeds)}' for e, v in verdict.items()) + ')')
    return lines, holds, verdict


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=10, help='seeds per environment type')
    parser.add_argument('--steps', type=int, default=20000, help='steps per run')
    parser.add_argument('--env-types', type=int, nargs='+', default=sorted(ENV_TYPES))
    parser.add_argument('--workers', type=int, default=2, help='processes (default 2)')
    parser.add_argument('--quick', action='store_true', help='smoke run: 2 seeds, 3000 steps')
    parser.add_argument('--json', metavar='PATH', help='write every result here as JSON')
    args = parser.parse_args(argv)
    if args.quick:
        args.seeds, args.steps = 2, 3000
    seeds = list(range(args.seeds))
    jobs = [(e, s, args.steps, CHECKPOINTS) for e in args.env_types for s in seeds]
    print(f'bench_learning: {len(args.env_types)} env types x {len(seeds)} seeds x '
          f'{args.steps} steps, pure core, {args.workers} workers '
          f'(python {platform.python_version()}, {os.cpu_count()} CPUs)', flush=True)
    start = time.perf_counter()
    if args.workers > 1:
        with multiprocessing.Pool(args.workers) as pool:
            runs = pool.map(one_run, jobs, chunksize=1)
    else:
        runs = [one_run(job) for job in jobs]
    wall = time.perf_counter() - start
    lines, holds, verdict = summarise(runs, args.env_types, seeds, args.steps, CHECKPOINTS)
    print('Definitions: ' + DEFINITION)
    print()
    print('\n'.join(lines))
    rate = statistics.median(r['rmlgs_steps_per_second'] for r in runs)
    print(f'\n{len(runs)} runs in {wall:.0f} s wall; pure core median {rate:.0f} steps/s per '
          'run (baselines included in the wall time)')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'definition': DEFINITION, 'steps': args.steps, 'seeds': seeds,
                       'env_types': args.env_types, 'target_holds': holds,
                       'seeds_all_learned_within_target': verdict, 'wall_s': wall,
                       'runs': runs}, f, indent=1)
        print(f'results: {args.json}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
