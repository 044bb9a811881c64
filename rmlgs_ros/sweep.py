"""
Results over seeds: ``sweep`` runs the pure core over environment types x seeds x variants.

A variant is an architecture, a schedule, a credit, an engine preset and a named parameter set
(``--params-sets FILE``, YAML or JSON: name -> parameters; a mapping named after an LCS applies
to that LCS only). Every run is an ``Experiment`` in a process pool or on a Dask cluster and
writes a report folder as the supervisor does; ``sweep.csv`` has a row per run.
"""

import argparse
import csv
import dataclasses
import io
import itertools
import json
import multiprocessing
import os
import statistics
import sys
import tarfile
import tempfile
import time
from typing import Dict, List, NamedTuple, Optional

from rmlgs_ros.core.classifier import Params, PRESETS
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.record import Episodes
from rmlgs_ros.core.reinforcement import Performance, TrainerConfig
from rmlgs_ros.core.roles import (ALL_LCS, ARCHITECTURES, check_options, CREDITS, Options,
                                  SCHEDULES)
from rmlgs_ros.core.world import ENV_TYPES, WorldConfig
from rmlgs_ros.report.writer import RunReport
import yaml

CHECKPOINTS = (1000, 5000, 20000)
MEASURES = (*ALL_LCS, 'system')
KEYS = ('env_type', 'seed', 'architecture', 'schedule', 'credit', 'preset', 'params', 'steps')


class Job(NamedTuple):
    """One run of the sweep."""

    env_type: int
    seed: int
    steps: int
    options: Options = Options()
    params_name: str = 'defaults'
    params: Optional[dict] = None  # lcs name -> Params fields (all given)
    folder: Optional[str] = None   # the report folder (None: no report, the measures only)
    preset: str = 'default'        # the engine preset under the parameter set

    @property
    def variant(self) -> str:
        """Return the variant's name: architecture, schedule, credit, preset and parameter set."""
        o = self.options
        sets = self.params_name if self.preset == 'default' else \
            f'{self.preset}_{self.params_name}'
        if o.architecture == 'flat':
            return f'flat_{sets}'
        return f'{o.architecture}_{o.schedule}_{o.credit}_{sets}'

    def variant_keys(self) -> dict:
        """Return the variant as config.json and summary.json name it."""
        o = self.options
        return {'architecture': o.architecture, 'schedule': o.schedule, 'credit': o.credit,
                'preset': self.preset, 'params': self.params_name,
                'pretrain_steps': o.pretrain_steps if o.schedule == 'modular' else 0}


class Tracker:
    """Per-measure first perfect block and the proportion correct at the checkpoints."""

    def __init__(self, performance: Dict[str, Performance], checkpoints=CHECKPOINTS):
        self.performance = performance
        self.checkpoints = set(checkpoints)
        self.first_perfect = dict.fromkeys(performance)
        self.at = {}

    def update(self, step: int) -> None:
        """Read the measures after ``step`` has been scored."""
        for name, p in self.performance.items():
            if self.first_perfect[name] is None and p.last_block == 1.0:
                self.first_perfect[name] = step
        if step + 1 in self.checkpoints:
            self.at[str(step + 1)] = {n: p.cumulative for n, p in self.performance.items()}


def run_one(job: Job, where: Optional[str] = None) -> dict:
    """Run one job, its report to ``where`` or ``job.folder`` (if any); return the summary."""
    params = {name: Params(**values) for name, values in (job.params or {}).items()}
    world = WorldConfig(env_type=job.env_type)
    trainer = TrainerConfig()
    experiment = Experiment(world, trainer, params, seed=job.seed, options=job.options)
    report = None
    if where or job.folder:
        report = RunReport(where or job.folder, {
            'env_type': job.env_type, 'steps': job.steps, 'seed': job.seed,
            'mode': f'pure core, {job.variant}', **job.variant_keys(),
            'world': {'width': world.width, 'height': world.height, 'goal': list(world.goal),
                      'emergency_distance': world.emergency_distance},
            'trainer': dataclasses.asdict(trainer),
            'lcs_params': {n: r.system.params.to_dict() for n, r in experiment.lcs.items()}})
    tracker = Tracker(experiment.program.performance)
    sampled, episodes = 0, Episodes()
    started = time.perf_counter()
    for _ in range(job.steps):
        record = experiment.step()
        tracker.update(record['step'])
        if report is not None:
            report.step(record)
            episode = episodes.note(record)
            if episode:
                report.episode(episode)
            for row in experiment.population[sampled:]:
                report.population(row)
            sampled = len(experiment.population)
    seconds = time.perf_counter() - started
    summary = {
        'env_type': job.env_type, 'seed': job.seed, 'steps': job.steps,
        'steps_done': job.steps, **job.variant_keys(), 'mode': 'pure core',
        **experiment.program.summary(),
        'first_perfect_block': tracker.first_perfect, 'P_at': tracker.at,
        'mistakes': {n: p.total - p.correct for n, p in experiment.program.performance.items()},
        'rules': {n: r.system.size for n, r in experiment.lcs.items()},
        'seconds': seconds, 'steps_per_second': job.steps / seconds if seconds else None,
        'report': job.folder}
    if report is not None:
        for name, lcs in experiment.lcs.items():
            lcs.system.save(report.path('rules', name + '.json'), fsync=False)
        report.finish(summary)
    return summary


def table_columns(checkpoints=CHECKPOINTS) -> List[str]:
    """Return the columns of ``sweep.csv``."""
    columns = list(KEYS)
    for name in MEASURES:
        columns += [f'{name}_P', f'{name}_last50', f'{name}_first_perfect', f'{name}_mistakes',
                    *(f'{name}_P@{c}' for c in checkpoints)]
    columns += ['episodes', 'caught', 'catch_rate', *(f'rules_{n}' for n in ALL_LCS),
                'rules_total', 'seconds', 'us_per_step', 'report']
    return columns


def table_row(summary: dict, checkpoints=CHECKPOINTS) -> dict:
    """Return one row of ``sweep.csv``: the run's figures, read from its summary (None: n/a)."""
    row = {k: summary[k] for k in KEYS}
    performance = summary['performance']
    for name in MEASURES:
        p = performance.get(name)
        row[f'{name}_P'] = p['cumulative'] if p else None
        row[f'{name}_last50'] = p['last_block'] if p else None
        row[f'{name}_first_perfect'] = summary['first_perfect_block'].get(name)
        row[f'{name}_mistakes'] = summary['mistakes'].get(name)
        for c in checkpoints:
            row[f'{name}_P@{c}'] = summary['P_at'].get(str(c), {}).get(name)
    row.update({'episodes': summary['episodes'], 'caught': summary['caught'],
                'catch_rate': summary['catch_rate']})
    for name in ALL_LCS:
        row[f'rules_{name}'] = summary['rules'].get(name)
    row['rules_total'] = sum(summary['rules'].values())
    row['seconds'] = summary['seconds']
    row['us_per_step'] = 1e6 * summary['seconds'] / summary['steps'] if summary['steps'] else None
    row['report'] = summary['report']
    return row


def write_table(path: str, summaries: List[dict]) -> None:
    """Write ``sweep.csv``: one row per run, empty cells where a figure does not apply."""
    columns = table_columns()
    with open(path, 'w', newline='') as f:
        writer = csv.DictWriter(f, columns)
        writer.writeheader()
        for summary in summaries:
            writer.writerow({k: '' if v is None else v for k, v in table_row(summary).items()})


def read_params_sets(path: Optional[str], preset: str = 'default') -> Dict[str, dict]:
    """
    Read named parameter sets; return name -> {lcs: every Params field}, each over ``preset``.

    Raise ``ValueError`` naming the set and the parameter when one is invalid.
    """
    if not path:
        return {'defaults': full_params({}, preset)}
    try:
        with open(path) as f:
            text = f.read()
        data = json.loads(text) if path.endswith('.json') else yaml.safe_load(text)
    except (OSError, ValueError, yaml.YAMLError) as e:
        raise ValueError(f'{path}: cannot read the parameter sets: '
                         + ' '.join(str(e).split())) from None  # on one line (YAML's are not)
    if not isinstance(data, dict) or not data:
        raise ValueError(f'{path}: expected a mapping of names to parameters')
    sets = {}
    for name, values in data.items():
        if not isinstance(values, dict) and values is not None:
            raise ValueError(f'{path}: set {name!r}: expected a mapping of parameters')
        try:
            sets[str(name)] = full_params(values or {}, preset)
        except (ValueError, TypeError) as e:
            raise ValueError(f'{path}: set {name!r}: {e}') from None
    return sets


def full_params(values: dict, preset: str = 'default') -> dict:
    """Return lcs -> every Params field: ``preset``, then common values and per-LCS sections."""
    common = {k: v for k, v in values.items() if k not in ALL_LCS}
    result = {}
    for lcs in ALL_LCS:
        own = values.get(lcs) or {}
        if not isinstance(own, dict):
            raise ValueError(f'{lcs}: expected a mapping of parameters')
        result[lcs] = Params.preset(preset, **common, **own).to_dict()
    return result


def variants(architectures, schedules, credits) -> List[tuple]:
    """Return the valid (architecture, schedule, credit) combinations, in the given order."""
    result = []
    for combo in itertools.product(architectures, schedules, credits):
        try:
            check_options(*combo)
        except ValueError:
            continue
        result.append(combo)
    # Flat only once, even when schedules or credits other than its own were asked for.
    if 'flat' in architectures and ('flat', 'holistic', 'immediate') not in result:
        result.append(('flat', 'holistic', 'immediate'))
    return result


def make_jobs(out: Optional[str], env_types, seeds, steps, combos, params_sets,
              pretrain_steps=1000, preset='default') -> List[Job]:
    """Return every job of a sweep (report folders under ``out``; None: no reports)."""
    jobs = []
    for (architecture, schedule, credit), (name, params), env_type, seed in itertools.product(
            combos, params_sets.items(), env_types, seeds):
        job = Job(env_type, seed, steps, Options(architecture, schedule, credit, pretrain_steps),
                  name, params, preset=preset)
        folder = os.path.join(out, f'{job.variant}_env{env_type}_seed{seed}') if out else None
        jobs.append(job._replace(folder=folder))
    return jobs


def run_jobs(jobs: List[Job], workers: int = 1, progress: bool = True,
             client=None) -> List[dict]:
    """Run the jobs in a pool of ``workers`` or on ``client``'s Dask cluster; return summaries."""
    from tqdm import tqdm
    bar = tqdm(total=len(jobs), unit='run', disable=not progress, file=sys.stderr,
               dynamic_ncols=True)
    results: List[Optional[dict]] = [None] * len(jobs)
    try:
        for i, summary in _completed(list(enumerate(jobs)), workers, client):
            results[i] = summary
            bar.update()
    finally:
        bar.close()
    return results


def _completed(items, workers, client):
    """Yield (index, summary) of each job as it ends."""
    if client is not None:
        from dask.distributed import as_completed
        with client:
            for future in as_completed(client.map(_packed, items, pure=False)):
                i, summary, report = future.result()
                if items[i][1].folder:
                    with tarfile.open(fileobj=io.BytesIO(report)) as tar:
                        tar.extractall(items[i][1].folder, filter='data')
                yield i, summary
    elif workers > 1:
        with multiprocessing.Pool(workers) as pool:
            yield from pool.imap_unordered(_indexed, items)
    else:
        yield from map(_indexed, items)


def _indexed(item):
    i, job = item
    return i, run_one(job)


def _packed(item):
    """Run a job on a cluster worker; return its index, summary and report folder as a tar."""
    i, job = item
    with tempfile.TemporaryDirectory(prefix='sweep_') as tmp:
        summary = run_one(job, tmp if job.folder else None)
        report = io.BytesIO()
        with tarfile.open(fileobj=report, mode='w') as tar:
            tar.add(tmp, arcname='.')
    return i, summary, report.getvalue()


def connect(address: str):
    """Return a Dask client of the scheduler at ``address`` (``ValueError`` if there is none)."""
    try:
        from dask.distributed import Client
    except ImportError:
        raise ValueError('--scheduler needs Dask: pip install "dask[distributed]"') from None
    try:
        return Client(address)
    except (OSError, ValueError) as e:
        raise ValueError(f'--scheduler {address}: {e}') from None


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='sweep', description='Run the pure core over environment types x seeds x variants '
        '(architecture, schedule, credit, parameter sets), one report folder per run and one '
        "CSV table (sweep.csv) of every run's figures.")
    parser.add_argument('--env-types', type=int, nargs='+', default=sorted(ENV_TYPES),
                        choices=sorted(ENV_TYPES), metavar='E', help='environment types (1-4)')
    parser.add_argument('--seeds', type=int, default=10, help='seeds 0..N-1 (default 10)')
    parser.add_argument('--first-seed', type=int, default=0, help='the first seed (default 0)')
    parser.add_argument('--steps', type=int, default=3000, help='steps per run (default 3000)')
    parser.add_argument('--architecture', nargs='+', default=['hierarchy'],
                        choices=ARCHITECTURES, help='hierarchy and/or flat')
    parser.add_argument('--schedule', nargs='+', default=['holistic'], choices=SCHEDULES,
                        help='holistic and/or modular (the hierarchy only)')
    parser.add_argument('--credit', nargs='+', default=['immediate'], choices=CREDITS,
                        help='immediate and/or bucket_brigade (the hierarchy only; not with '
                        'modular)')
    parser.add_argument('--pretrain-steps', type=int, default=1000,
                        help='modular: steps that LCS-1 and LCS-2 learn before LCS-C')
    parser.add_argument('--preset', nargs='+', default=['default'], choices=list(PRESETS),
                        help='engine presets, each under every parameter set: '
                        f'{", ".join(PRESETS)} (default: default)')
    parser.add_argument('--params-sets', metavar='FILE',
                        help='named parameter sets, YAML or JSON (default: one set, defaults)')
    parser.add_argument('--workers', type=int, default=os.cpu_count() or 1,
                        help=f"processes (default the machine's cores: {os.cpu_count()})")
    parser.add_argument('--scheduler', metavar='ADDRESS', help='run on the Dask cluster of '
                        'this scheduler (e.g. tcp://host:8786) instead of the process pool')
    parser.add_argument('--out', metavar='DIR', help='the sweep folder (default '
                        'runs/sweep_<time>)')
    parser.add_argument('--no-figures', action='store_true',
                        help='do not draw the over-seeds figures at the end')
    parser.add_argument('--run-figures', action='store_true',
                        help="also draw each run's own figures (slow)")
    parser.add_argument('--no-progress', action='store_true', help='no progress bar')
    args = parser.parse_args(argv)
    for name in ('seeds', 'steps', 'workers', 'pretrain_steps'):
        if getattr(args, name) < 1:
            parser.error(f'--{name.replace("_", "-")}: must be at least 1')
    if args.first_seed < 0:
        parser.error('--first-seed: must be at least 0')
    return args


def main(argv=None) -> int:
    """Run a sweep (``sweep --help``)."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    combos = variants(args.architecture, args.schedule, args.credit)
    if not combos:
        print('sweep: error: no valid combination of --architecture, --schedule and --credit '
              '(modular does not go with bucket_brigade)', file=sys.stderr)
        return 2
    try:
        params_sets = {p: read_params_sets(args.params_sets, p) for p in args.preset}
        client = connect(args.scheduler) if args.scheduler else None
    except ValueError as e:
        print(f'sweep: error: {e}', file=sys.stderr)
        return 2
    out = args.out or os.path.join('runs', time.strftime('sweep_%Y%m%d-%H%M%S'))
    os.makedirs(out, exist_ok=True)
    seeds = range(args.first_seed, args.first_seed + args.seeds)
    jobs = [job for preset, sets in params_sets.items()
            for job in make_jobs(out, args.env_types, seeds, args.steps, combos, sets,
                                 args.pretrain_steps, preset)]
    where = f'the Dask scheduler {args.scheduler}' if client else f'{args.workers} workers'
    sets = len(params_sets[args.preset[0]])
    print(f'sweep: {len(jobs)} runs ({len(combos)} variants x {len(params_sets)} presets x '
          f'{sets} parameter sets x {len(args.env_types)} env types x {args.seeds} seeds x '
          f'{args.steps} steps), {where} -> {out}', flush=True)
    started = time.perf_counter()
    summaries = run_jobs(jobs, args.workers, not args.no_progress, client)
    table = os.path.join(out, 'sweep.csv')
    write_table(table, summaries)
    print(f'sweep: {len(jobs)} runs in {time.perf_counter() - started:.0f} s; table: {table}')
    for line in summary_lines(summaries):
        print(line)
    if not args.no_figures or args.run_figures:
        from rmlgs_ros.report import figures
        if args.run_figures:
            for job in jobs:
                figures.make_figures(job.folder)
        if not args.no_figures:
            for path in figures.make_over_seeds([j.folder for j in jobs],
                                                os.path.join(out, 'figures')):
                print(path)
    return 0


def _median(values) -> str:
    values = [v for v in values if v is not None]
    return f'{statistics.median(values):.3f}' if values else '-'


def summary_lines(summaries: List[dict]) -> List[str]:
    """Return one line per (variant, env type): median system P, last50 and catch rate."""
    groups: Dict[tuple, List[dict]] = {}
    for s in summaries:
        groups.setdefault(tuple(s[k] for k in (*KEYS[2:7], 'env_type')), []).append(s)
    return [f'  {"/".join(key[:5])} env {key[5]}: {len(runs)} runs, median system P '
            f'{_median(r["performance"]["system"]["cumulative"] for r in runs)}, last50 '
            f'{_median(r["performance"]["system"]["last_block"] for r in runs)}, catch rate '
            f'{_median(r["catch_rate"] for r in runs)}' for key, runs in groups.items()]
