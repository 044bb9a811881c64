"""
The report folder of one run, written as the run goes (so a long run does not grow in memory).

``config.json`` (the configuration and versions), ``steps.csv`` (one row a step),
``episodes.csv`` (one row an episode), ``events.csv`` (nodes that died, restarts),
``population.csv`` (each LCS's population every 100 of its cycles, when the run samples it),
``summary.json`` (the final measures), ``rules/<lcs>.json`` (each LCS's final rule store in the
engine's save format), ``state/`` (the world's and trainer's checkpoints) and ``logs/``.
"""

import csv
import importlib.metadata
import json
import os
import platform
import time

import numpy as np

import rmlgs_ros
from rmlgs_ros.core.hierarchy import POPULATION_FIELDS

STEP_COLUMNS = ('step', 'light_x', 'light_y', 'robots', 'active', 'observation', 'lcs_c_action',
                'lcs', 'action', 'lcs_c_reward', 'lcs_reward', 'lcs_c_correct', 'lcs_correct')
EPISODE_COLUMNS = ('episode', 'outcome', 'steps', 'end_step')
EVENT_COLUMNS = ('time_s', 'step', 'node', 'event', 'detail')
POPULATION_COLUMNS = POPULATION_FIELDS


def versions() -> dict:
    """Return the versions of rmlgs_ros, rclpy (as installed) and numpy."""
    rclpy_version = None
    for dist in ('rclpy', 'ros-rclpy', 'ros-jazzy-rclpy'):
        try:
            rclpy_version = importlib.metadata.version(dist)
            break
        except importlib.metadata.PackageNotFoundError:
            continue
    return {'rmlgs_ros': rmlgs_ros.__version__, 'rclpy': rclpy_version,
            'ros_distro': os.environ.get('ROS_DISTRO'), 'numpy': np.__version__,
            'python': platform.python_version()}


def run_name(env_type: int, seed: int) -> str:
    """Return a report folder name: the time, the environment type and the seed."""
    return time.strftime('%Y%m%d-%H%M%S') + f'_env{env_type}_seed{seed}'


def step_row(record: dict) -> list:
    """Return the CSV row of a step record."""
    robots = ';'.join(f'{x}:{y}' for x, y in record['robots'])
    return [record['step'], *record['light'], robots, record['active'], record['observation'],
            record['lcs_c_action'], record['lcs'], record['action'], record['lcs_c_reward'],
            record['lcs_reward'], int(record['lcs_c_correct']), int(record['lcs_correct'])]


class RunReport:
    """Writes one run's report folder."""

    def __init__(self, folder: str, config: dict):
        self.folder = folder
        os.makedirs(os.path.join(folder, 'rules'), exist_ok=True)
        os.makedirs(os.path.join(folder, 'logs'), exist_ok=True)
        with open(self.path('config.json'), 'w') as f:
            json.dump({**config, 'versions': versions()}, f, indent=1)
        self._steps = open(self.path('steps.csv'), 'w', newline='')
        self._episodes = open(self.path('episodes.csv'), 'w', newline='')
        self._step_csv = csv.writer(self._steps)
        self._episode_csv = csv.writer(self._episodes)
        self._events = open(self.path('events.csv'), 'w', newline='')
        self._event_csv = csv.writer(self._events)
        self._step_csv.writerow(STEP_COLUMNS)
        self._episode_csv.writerow(EPISODE_COLUMNS)
        self._event_csv.writerow(EVENT_COLUMNS)
        self._started = time.monotonic()
        self._population = None  # population.csv, opened at its first row

    def path(self, *parts) -> str:
        """Return a path inside the report folder."""
        return os.path.join(self.folder, *parts)

    def step(self, record: dict) -> None:
        """Append one step."""
        self._step_csv.writerow(step_row(record))

    def episode(self, episode: dict) -> None:
        """Append one ended episode."""
        self._episode_csv.writerow([episode[k] for k in EPISODE_COLUMNS])

    def event(self, step: int, node: str, event: str, detail: str = '') -> None:
        """Append one event of the run (a node died, was restarted, ...)."""
        self._event_csv.writerow([f'{time.monotonic() - self._started:.3f}', step, node, event,
                                  detail])
        self._events.flush()

    def population(self, row: dict) -> None:
        """Append one population sample of an LCS (the columns of ``POPULATION_COLUMNS``)."""
        if self._population is None:
            self._population = open(self.path('population.csv'), 'w', newline='')
            self._population_csv = csv.writer(self._population)
            self._population_csv.writerow(POPULATION_COLUMNS)
        self._population_csv.writerow([row[k] for k in POPULATION_COLUMNS])

    def finish(self, summary: dict) -> None:
        """Write the summary and close the logs."""
        for f in (self._steps, self._episodes, self._events, self._population):
            if f is not None:
                f.close()
        with open(self.path('summary.json'), 'w') as f:
            json.dump(summary, f, indent=1)
