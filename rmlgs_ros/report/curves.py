"""The series the figures draw, derived from a ``Report`` (no drawing here)."""

from typing import Dict, List, NamedTuple, Optional, Tuple

import numpy as np
from rmlgs_ros.core.roles import ALL_LCS, FLAT, move_and_cells
from rmlgs_ros.core.world import move_of, walk
from rmlgs_ros.report.reader import Cell, Report

CURVE_NAMES = (*ALL_LCS, 'system')
TOP_RULES = 12


class Curve(NamedTuple):
    """One measure of one LCS: its responses, and its proportion correct from the start."""

    step: np.ndarray        # the run's step of each response
    correct: np.ndarray     # 1 if that response was correct
    cumulative: np.ndarray  # correct / responses up to and including each response
    block_step: np.ndarray  # the step at which each block of ``block`` responses completed
    block: np.ndarray       # proportion correct in each completed block


def performance_curves(steps: Dict[str, np.ndarray], block: int = 50) -> Dict[str, Curve]:
    """
    Return the curves of LCS-C, LCS-1, LCS-2 and the system (a flat run: ``flat``, ``system``).

    LCS-C responds every step it acts, LCS-1 and LCS-2 at the steps routed to them; the system's
    response of a step is correct when every response of the step was.
    """
    step = steps['step']
    ok_c, ok_x = steps['lcs_c_correct'] != 0, steps['lcs_correct'] != 0
    every = np.ones(len(step), bool)
    if np.any(steps['lcs'] == FLAT):
        chosen = {FLAT: (every, ok_x), 'system': (every, ok_x)}
    else:
        chosen = {'lcs_c': (steps['lcs_c_action'] != '', ok_c),
                  'lcs_1': (steps['lcs'] == 'lcs_1', ok_x),
                  'lcs_2': (steps['lcs'] == 'lcs_2', ok_x),
                  'system': (every, ok_c & ok_x)}
    curves = {}
    for name, (mask, ok) in chosen.items():
        correct = ok[mask].astype(np.int64)
        count = np.arange(1, len(correct) + 1)
        blocks = len(correct) // block
        curves[name] = Curve(step[mask], correct, np.cumsum(correct) / count,
                             step[mask][block - 1::block][:blocks],
                             correct[:blocks * block].reshape(blocks, block).mean(axis=1))
    return curves


class Path(NamedTuple):
    """One episode as drawn: every position before each step, and where the last step ended."""

    first_step: int
    last_step: int
    outcome: Optional[str]           # 'caught', 'goal', or None (the run stopped in it)
    light: List[Cell]                # the light's cells, the cell it ended on last
    robots: List[List[Cell]]         # each robot's cells, the cell it ended on last
    moves: List[Tuple[int, str, Cell, Cell]]  # (robot, lcs, from, to) of every robot move


def episode_spans(report: Report) -> List[Tuple[int, int, Optional[str]]]:
    """Return ``(first step, last step, outcome)`` of every episode, the unfinished one last."""
    first, last = int(report.steps['step'][0]), int(report.steps['step'][-1])
    spans = []
    for episode in report.episodes:
        if episode['end_step'] >= first:
            spans.append((first, episode['end_step'], episode['outcome']))
            first = episode['end_step'] + 1
    if first <= last:
        spans.append((first, last, None))
    return spans


def episode_path(report: Report, first: int, last: int, outcome: Optional[str]) -> Path:
    """Return the light's and the robots' paths over steps ``first`` to ``last``."""
    s = report.steps
    rows = range(first - int(s['step'][0]), last - int(s['step'][0]) + 1)
    light = [(int(s['light_x'][i]), int(s['light_y'][i])) for i in rows]
    robots = [[tuple(int(v) for v in s['robots'][i, k]) for i in rows]
              for k in range(s['robots'].shape[1])]
    # Where the last step ended (the next row is already the next episode's start).
    active = int(s['active'][rows[-1]])
    lcs, action = str(s['lcs'][rows[-1]]), str(s['action'][rows[-1]])
    move, cells = move_and_cells(lcs, action)
    end = walk(robots[active][-1], move, cells, light[-1], report.width, report.height)
    for k, path in enumerate(robots):
        path.append(end if k == active else path[-1])
    if outcome in ('goal', 'caught'):  # the light ended on the goal, or where it was caught
        light.append(tuple(report.goal) if outcome == 'goal' else end)
    moves = []
    for j, i in enumerate(rows):
        k = int(s['active'][i])
        if j + 1 < len(robots[k]) and robots[k][j] != robots[k][j + 1]:
            lcs = str(s['lcs'][i])
            if lcs == FLAT:  # drawn as the hierarchy's move of as many cells
                lcs = 'lcs_2' if move_and_cells(lcs, str(s['action'][i]))[1] == 2 else 'lcs_1'
            moves.append((k, lcs, robots[k][j], robots[k][j + 1]))
    return Path(first, last, outcome, light, robots, moves)


DIRECTION_NAMES = {(0, 1): 'N', (1, 1): 'NE', (1, 0): 'E', (1, -1): 'SE', (0, -1): 'S',
                   (-1, -1): 'SW', (-1, 0): 'W', (-1, 1): 'NW', (0, 0): 'stay'}


def rule_meaning(lcs: str, action: str) -> str:
    """Return what an action does: LCS-C's route, or LCS-1's / LCS-2's compass move."""
    if lcs == 'lcs_c':
        return 'to LCS-2' if action == '1' else 'to LCS-1'
    if lcs == FLAT:
        return DIRECTION_NAMES[move_of(action[:4])] + (' x2' if action[4] == '1' else ' x1')
    return DIRECTION_NAMES[move_of(action)]


def strongest_rules(data: dict, k: int = TOP_RULES) -> List[Tuple[str, str, float]]:
    """Return the ``k`` strongest ``(condition, action, strength)`` of a saved rule store."""
    rules = [(str(c), str(a), float(s)) for c, a, s, *_ in data['rules']]
    return sorted(rules, key=lambda r: -r[2])[:k]


def population_values(data: Dict[str, np.ndarray], key: str, increments: bool) -> np.ndarray:
    """Return one LCS's series of a population panel (a counter per sample when ``increments``)."""
    return np.diff(data[key], prepend=0.0) if increments else data[key]


class Band(NamedTuple):
    """A measure over runs at each step: the median and the interquartile range."""

    step: np.ndarray
    median: np.ndarray
    q25: np.ndarray
    q75: np.ndarray
    runs: int


def step_series(at: np.ndarray, values: np.ndarray, length: int) -> np.ndarray:
    """Return the value in force at each step 0..length-1: the latest at or before it."""
    series = np.full(length, np.nan)
    index = np.searchsorted(at, np.arange(length), side='right') - 1
    known = index >= 0
    series[known] = values[index[known]]
    return series


def run_series(curve: Curve, length: int, kind: str) -> np.ndarray:
    """Return a curve as a value per step: its proportion from the start, or its last block."""
    if kind == 'fig6':
        return step_series(curve.step, curve.cumulative, length)
    return step_series(curve.block_step, curve.block, length)


def band(series: List[np.ndarray]) -> Band:
    """Return the median and quartiles over runs, at each step (NaN where no run has a value)."""
    stack = np.vstack(series)
    median, q25, q75 = (np.full(stack.shape[1], np.nan) for _ in range(3))
    known = ~np.all(np.isnan(stack), axis=0)
    if known.any():
        q25[known], median[known], q75[known] = np.nanpercentile(stack[:, known], (25, 50, 75),
                                                                 axis=0)
    return Band(np.arange(stack.shape[1]), median, q25, q75, len(series))


def variant_label(config: dict) -> str:
    """Return a run's variant: its architecture, schedule, credit, preset and parameter set."""
    if config.get('architecture', 'hierarchy') == 'flat':
        label = 'flat (one LCS)'
    else:
        label = 'hierarchy'
        if config.get('schedule', 'holistic') != 'holistic':
            label += (f', {config["schedule"]} (LCS-1/2 first, '
                      f'{config.get("pretrain_steps", "?")} steps)')
        if config.get('credit', 'immediate') != 'immediate':
            label += ', ' + str(config['credit']).replace('_', ' ')
    if preset_of(config) != 'default':
        label += f', preset {preset_of(config)}'
    if config.get('params') not in (None, 'defaults'):
        label += f', {config["params"]}'
    return label


def preset_of(config: dict) -> str:
    """Return the engine preset a run started from (a report that names none: ``default``)."""
    return config.get('preset', 'default')


def over_seeds_bands(reports: List[Report]) -> Dict[int, Dict[str, Dict[str, Dict[str, Band]]]]:
    """Return env type -> variant -> fig6 / fig7 -> measure -> Band (runs cut to the shortest)."""
    result = {}
    by_env: Dict[int, List[Report]] = {}
    for report in reports:
        by_env.setdefault(report.config.get('env_type'), []).append(report)
    for env, group in by_env.items():
        length = min(len(r.steps['step']) for r in group)
        curves: Dict[str, List[Dict[str, Curve]]] = {}
        for report in group:
            curves.setdefault(variant_label(report.config), []).append(
                performance_curves(report.steps, report.block))
        result[env] = {
            variant: {kind: {name: band([run_series(c[name], length, kind) for c in runs])
                             for name in CURVE_NAMES if all(name in c for c in runs)}
                      for kind in ('fig6', 'fig7')}
            for variant, runs in curves.items()}
    return result
