"""
The report folder of one run, written as the run goes (the README lists its files).

Each row is flushed as it is written, so a supervisor killed with SIGKILL loses at most the step
it was writing. ``rmlgs_ros.report.reader`` reads the folder.
"""

import csv
import importlib.metadata
import itertools
import json
import os
import platform
import time

import numpy as np

import rmlgs_ros
from rmlgs_ros.core.files import write_text
from rmlgs_ros.core.record import APPLIED_FIELDS
from rmlgs_ros.core.roles import POPULATION_FIELDS

# Beside the LCS's action, what the world applied (the record's APPLIED_FIELDS): the move in
# cells, where the active robot and the light ended.
APPLIED_COLUMNS = ('applied_dx', 'applied_dy', 'robot_after_x', 'robot_after_y', 'light_after_x',
                   'light_after_y')
STEP_COLUMNS = ('step', 'light_x', 'light_y', 'robots', 'active', 'observation', 'lcs_c_action',
                'lcs', 'action', *APPLIED_COLUMNS, 'lcs_c_reward', 'lcs_reward', 'lcs_c_correct',
                'lcs_correct')
EPISODE_COLUMNS = ('episode', 'outcome', 'steps', 'end_step')
EVENT_COLUMNS = ('time_s', 'step', 'node', 'event', 'detail')


class ReportWriteError(OSError):
    """A report file could not be written (a full disk, a folder that went away)."""


def _write_error(name: str, e: OSError) -> ReportWriteError:
    error = ReportWriteError(f'{name}: {e.strerror or e}')
    error.errno = e.errno
    return error


def versions() -> dict:
    """Return the versions of rmlgs_ros, rclpy (as installed), the distribution and numpy."""
    rclpy_version = None
    for dist in ('rclpy', 'ros-rclpy', 'ros-jazzy-rclpy'):
        try:
            rclpy_version = importlib.metadata.version(dist)
            break
        except importlib.metadata.PackageNotFoundError:
            continue
    major = (rclpy_version or '7').split('.')[0]  # rclpy's major version names its distribution
    distro = os.environ.get('ROS_DISTRO') or {'3': 'humble', '9': 'kilted'}.get(major, 'jazzy')
    return {'rmlgs_ros': rmlgs_ros.__version__, 'rclpy': rclpy_version, 'ros_distro': distro,
            'numpy': np.__version__, 'python': platform.python_version()}


def run_name(env_type: int, seed: int) -> str:
    """Return a report folder name: the time, the environment type and the seed."""
    return time.strftime('%Y%m%d-%H%M%S') + f'_env{env_type}_seed{seed}'


def new_folder(path: str) -> str:
    """Create the folder ``path`` exclusively (else ``path_2``, ``path_3``, ...); return it."""
    os.makedirs(os.path.dirname(path) or '.', exist_ok=True)
    for n in itertools.count(1):
        folder = path if n == 1 else f'{path}_{n}'
        try:
            os.mkdir(folder)
            return folder
        except FileExistsError:
            continue


def step_row(record: dict) -> list:
    """Return the CSV row of a step record."""
    robots = ';'.join(f'{x}:{y}' for x, y in record['robots'])
    return [record['step'], *record['light'], robots, record['active'], record['observation'],
            record['lcs_c_action'], record['lcs'], record['action'],
            *(v for k in APPLIED_FIELDS for v in record[k]), record['lcs_c_reward'],
            record['lcs_reward'], int(record['lcs_c_correct']), int(record['lcs_correct'])]


class _Table:
    """One CSV file of the report, flushed after every row."""

    def __init__(self, path: str, columns):
        self.path = path
        self.file = open(path, 'w', newline='')
        self.csv = csv.writer(self.file)
        self.write(columns)

    def write(self, row) -> None:
        self.csv.writerow(row)
        self.file.flush()


class RunReport:
    """Writes one run's report folder (``ReportWriteError`` when a write fails)."""

    def __init__(self, folder: str, config: dict):
        self.folder = folder
        self._tables = {}
        os.makedirs(os.path.join(folder, 'rules'), exist_ok=True)
        os.makedirs(os.path.join(folder, 'logs'), exist_ok=True)
        with open(self.path('config.json'), 'w') as f:
            json.dump({**config, 'versions': versions()}, f, indent=1)
        for name, columns in (('steps.csv', STEP_COLUMNS), ('episodes.csv', EPISODE_COLUMNS),
                              ('events.csv', EVENT_COLUMNS)):
            self._tables[name] = _Table(self.path(name), columns)
        self._started = time.monotonic()

    def path(self, *parts) -> str:
        """Return a path inside the report folder."""
        return os.path.join(self.folder, *parts)

    def _write(self, name: str, row, columns=()) -> None:
        try:
            if name not in self._tables:  # made at its first row
                self._tables[name] = _Table(self.path(name), columns)
            self._tables[name].write(row)
        except OSError as e:
            raise _write_error(name, e) from None

    def step(self, record: dict) -> None:
        """Append one step."""
        self._write('steps.csv', step_row(record))

    def episode(self, episode: dict) -> None:
        """Append one ended episode."""
        self._write('episodes.csv', [episode[k] for k in EPISODE_COLUMNS])

    def event(self, step: int, node: str, event: str, detail: str = '') -> None:
        """Append one event of the run (a node died, was restarted, ...)."""
        self._write('events.csv', [f'{time.monotonic() - self._started:.3f}', step, node, event,
                                   detail])

    def population(self, row: dict) -> None:
        """Append one population sample of an LCS (the columns of ``POPULATION_FIELDS``)."""
        self._write('population.csv', [row[k] for k in POPULATION_FIELDS], POPULATION_FIELDS)

    def finish(self, summary: dict) -> None:
        """Close the tables and write the summary (``ReportWriteError`` if it cannot be)."""
        for table in self._tables.values():
            try:
                table.file.close()
            except OSError:
                pass  # its last row was refused already (and reported)
        try:
            write_text(self.path('summary.json'), json.dumps(summary, indent=1))
        except OSError as e:
            raise _write_error('summary.json', e) from None
