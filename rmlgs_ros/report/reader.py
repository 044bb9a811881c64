"""
The reader of a run's report folder (the files ``rmlgs_ros.report.writer`` writes), validated.

``load_report(folder)`` reads it into a :class:`Report`, or raises :class:`ReportError` saying
what is wrong. A cut last line is dropped; the steps are kept in order, each once, up to a gap.
"""

import csv
import os
from typing import Dict, List, NamedTuple, Optional, Tuple

import numpy as np
from rmlgs_ros.core.classifier import ClassifierSystem
from rmlgs_ros.core.files import read_data
from rmlgs_ros.core.roles import ALL_LCS, POPULATION_FIELDS
from rmlgs_ros.report.writer import APPLIED_COLUMNS, EPISODE_COLUMNS, STEP_COLUMNS
import yaml

DEFAULT_GRID = (20, 20, (10, 10))

Cell = Tuple[int, int]


def file_parameters(text: Optional[str]) -> dict:
    """Return ``{name: value}`` of every section of a parameter file's text, later ones winning."""
    try:
        data = yaml.safe_load(text or '')
    except yaml.YAMLError:
        return {}
    values = {}
    for section in data.values() if isinstance(data, dict) else ():
        params = section.get('ros__parameters') if isinstance(section, dict) else None
        if isinstance(params, dict):
            values.update(params)
    return values


def grid_size(parameters: Optional[str]) -> Tuple[int, int, Tuple[int, int]]:
    """Return ``(width, height, goal)`` of a parameter file's text (the default if invalid)."""
    values = file_parameters(parameters)
    width, height = (v if isinstance(v, int) and v > 0 else default for v, default in
                     zip((values.get('world.width'), values.get('world.height')), DEFAULT_GRID))
    cell = values.get('world.goal')
    ok = isinstance(cell, list) and len(cell) == 2 and all(isinstance(v, int) for v in cell)
    return width, height, tuple(cell) if ok else DEFAULT_GRID[2]


class ReportError(ValueError):
    """The folder is not a report folder (or one too damaged to draw)."""


class Report(NamedTuple):
    """What the figures need from a report folder."""

    folder: str
    config: dict
    steps: Dict[str, np.ndarray]   # one array per STEP_COLUMNS name; robots as (n, k, 2) ints
    episodes: List[dict]           # complete episodes whose steps are all in steps.csv
    summary: Optional[dict]
    rules: Dict[str, dict]         # lcs name -> the engine's saved state
    width: int
    height: int
    goal: Cell
    emergency_distance: int
    block: int


def _read_json(path: str, required: bool):
    """Return a JSON file's data; a rule store's binary checkpoint (a killed run's): its state."""
    try:
        data, arrays = read_data(path)
        return data if arrays is None else ClassifierSystem.from_file(path).state()
    except FileNotFoundError:
        if required:
            raise ReportError(f'no {os.path.basename(path)}') from None
        return None
    except (OSError, ValueError) as e:
        raise ReportError(f'{os.path.basename(path)} is unreadable: {e}') from None


def _csv(path: str, required: bool = False) -> Optional[list]:
    """Return the rows of one of the report's CSV files (None: an optional one is missing)."""
    name = os.path.basename(path)
    try:
        with open(path, newline='') as f:
            return list(csv.reader(f))
    except FileNotFoundError:
        if required:
            raise ReportError(f'no {name}') from None
        return None
    except (OSError, UnicodeDecodeError, csv.Error) as e:
        raise ReportError(f'{name} is unreadable: {e}') from None


def _dicts(rows: list) -> List[dict]:
    """Return the whole rows after the header as dicts of its names (a cut last line dropped)."""
    return [dict(zip(rows[0], row)) for row in rows[1:] if len(row) == len(rows[0])]


def read_steps(path: str) -> Dict[str, np.ndarray]:
    """Read ``steps.csv`` into one numpy array per column (``robots``: shape (steps, k, 2))."""
    rows = _csv(path, required=True)
    header = rows[0] if rows else []
    missing = [c for c in STEP_COLUMNS if c not in header]
    if missing:
        raise ReportError('steps.csv does not start with the step columns '
                          f'({",".join(STEP_COLUMNS[:3])},...; missing {",".join(missing)})')
    rows = [r for r in rows[1:] if len(r) == len(header)]  # a cut last line is dropped
    if not rows:
        raise ReportError('steps.csv has no steps')
    cols = dict(zip(header, zip(*rows)))
    try:
        steps = {name: np.array(cols[name], dtype=np.int64)
                 for name in ('step', 'light_x', 'light_y', 'active', 'lcs_c_correct',
                              'lcs_correct', *APPLIED_COLUMNS)}
        steps.update({name: np.array(cols[name], dtype=np.float64)
                      for name in ('lcs_c_reward', 'lcs_reward')})
        steps.update({name: np.array(cols[name], dtype=str)
                      for name in ('observation', 'lcs_c_action', 'lcs', 'action')})
        steps['robots'] = np.array([[cell.split(':') for cell in text.split(';')]
                                    for text in cols['robots']], dtype=np.int64)
    except ValueError as e:
        raise ReportError(f'steps.csv has a malformed value: {e}') from None
    # In step order, each step once, as far as the steps follow each other without a gap.
    _, order = np.unique(steps['step'], return_index=True)
    gaps = np.flatnonzero(np.diff(steps['step'][order]) != 1)
    if len(gaps):
        order = order[:gaps[0] + 1]
    return {name: values[order] for name, values in steps.items()}


def read_episodes(path: str, first: int, last: int) -> List[dict]:
    """Read ``episodes.csv``: the episodes that ended within steps ``first`` to ``last``."""
    rows = _csv(path)
    if rows is None:
        return []
    if not set(EPISODE_COLUMNS) <= set(rows[0] if rows else ()):
        raise ReportError('episodes.csv does not have the episode columns')
    try:
        episodes = [{'episode': int(row['episode']), 'outcome': row['outcome'],
                     'steps': int(row['steps']), 'end_step': int(row['end_step'])}
                    for row in _dicts(rows)]
    except (KeyError, ValueError) as e:
        raise ReportError(f'episodes.csv is unreadable: {e}') from None
    return sorted((e for e in episodes if first <= e['end_step'] <= last),
                  key=lambda e: e['end_step'])


def read_population(path: str) -> Dict[str, Dict[str, np.ndarray]]:
    """Read ``population.csv``: lcs -> column -> array ({} when there is no file)."""
    result: Dict[str, Dict[str, list]] = {}
    try:
        for row in _dicts(_csv(path) or []):
            columns = result.setdefault(row['lcs'], {})
            for key in POPULATION_FIELDS[1:]:  # after the lcs, the numbers
                columns.setdefault(key, []).append(float(row[key]))
    except (KeyError, ValueError) as e:
        raise ReportError(f'population.csv has a malformed row: {e}') from None
    return {lcs: {k: np.array(v) for k, v in columns.items()} for lcs, columns in result.items()}


def run_geometry(folder: str):
    """Return the run's grid width, height, goal, emergency distance and block size."""
    try:
        with open(os.path.join(folder, 'parameters.yaml')) as f:
            text = f.read()
    except (OSError, UnicodeDecodeError):
        text = ''
    values = file_parameters(text)
    try:
        emergency = int(values.get('world.emergency_distance', 4))
        block = int(values.get('trainer.block', 50))
    except (TypeError, ValueError) as e:
        raise ReportError(f'the world parameters are invalid: {e}') from None
    if block < 1:
        raise ReportError('the world parameters are invalid')
    return (*grid_size(text), emergency, block)


def load_report(folder: str) -> Report:
    """Read a report folder; raise ``ReportError`` if it is not one."""
    if not os.path.isdir(folder):
        raise ReportError('not a folder')
    config = _read_json(os.path.join(folder, 'config.json'), required=True)
    if not isinstance(config, dict):
        raise ReportError('config.json is not an object')
    steps = read_steps(os.path.join(folder, 'steps.csv'))
    episodes = read_episodes(os.path.join(folder, 'episodes.csv'), int(steps['step'][0]),
                             int(steps['step'][-1]))
    summary = _read_json(os.path.join(folder, 'summary.json'), required=False)
    rules = {}
    for name in ALL_LCS:
        data = _read_json(os.path.join(folder, 'rules', name + '.json'), required=False)
        if isinstance(data, dict) and isinstance(data.get('rules'), list):
            rules[name] = data
    width, height, goal, emergency, block = run_geometry(folder)
    return Report(folder, config, steps, episodes, summary, rules, width, height, goal,
                  emergency, block)


def report_folders(paths: List[str]) -> List[str]:
    """Return the report folders among ``paths`` (a sweep folder: its subfolders)."""
    folders = []
    for path in paths:
        if os.path.isfile(os.path.join(path, 'config.json')) or not os.path.isdir(path):
            folders.append(path)
            continue
        folders += sorted(os.path.join(path, d) for d in os.listdir(path)
                          if os.path.isfile(os.path.join(path, d, 'config.json')))
    return folders
