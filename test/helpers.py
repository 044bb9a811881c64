"""
The tests' helpers: waits, the pure core's runs, the five nodes on one executor, the supervisor.

Test modules import them from here (``from helpers import System``), never from one another;
the fixtures are in conftest.py. Every wait ends at a ``deadline``, scaled by
RMLGS_TEST_TIMEOUT_SCALE (default 1) for a slower machine. This module imports no ROS 2 at its
top, so that the pure tests run without it: ``needs_ros`` tells which test modules do not.
"""

import ast
import csv
import importlib.util
import json
import math
import os
from pathlib import Path
import re
import select
import subprocess
import sys
import time
import uuid

from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.record import check_record
from rmlgs_ros.core.roles import Options
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.report.writer import step_row

BIN = os.path.dirname(sys.executable)  # the venv's console scripts: the installed executables
ROOT = Path(__file__).resolve().parents[1]
SCALE = float(os.environ.get('RMLGS_TEST_TIMEOUT_SCALE', '1'))
ROS_HELPERS = {'BIN', 'supervisor', 'System'}  # the installed executables, the nodes in process
# The modules of a ROS 2 distribution (rclpy, the messages, the ament linters): its requirements'.
DISTRO_MODULES = frozenset(re.findall(r'#\s*import:\s*(\S+)', '\n'.join(
    f.read_text() for pattern in ('ros-*.txt', 'lint-*.txt')
    for f in (ROOT / 'requirements').glob(pattern))))


def timeout(seconds: float) -> float:
    """Return ``seconds`` scaled by RMLGS_TEST_TIMEOUT_SCALE: the length of every wait."""
    return seconds * SCALE


def deadline(seconds: float) -> float:
    """Return the monotonic time at which a wait of ``seconds`` (scaled) gives up."""
    return time.monotonic() + timeout(seconds)


def wait_for(done, seconds, what, explain=str):
    """
    Poll ``done()`` until it returns a true value, and return that value.

    After ``seconds`` (scaled) it fails saying ``what`` it waited for and ``explain()`` (for a
    supervised run, ``diagnosis``: the supervisor's output and the nodes' logs).
    """
    end = deadline(seconds)
    while not (value := done()):
        if time.monotonic() >= end:
            raise AssertionError(f'waited {timeout(seconds):g} s for {what}\n{explain()}')
        time.sleep(0.05)
    return value


def spin_until(executor, done, seconds):
    """Spin ``executor`` until ``done()`` is true or ``seconds`` (scaled) pass; return it."""
    end = deadline(seconds)
    while not done() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    return done()


def matches(condition, message):
    """Whether a ternary condition matches a message (written out, independent of the code)."""
    return all(c == '#' or c == m for c, m in zip(condition, message))


def best_rule(cs, message):
    """Return the matching rule with the highest deterministic bid (first on a tie), or None."""
    p = cs.params
    best, best_bid = None, -math.inf
    for rule in cs.rules():
        if matches(rule.condition, message):
            bid = p.c_bid * (p.bid1 + p.bid2 * rule.specificity) * rule.strength
            if bid > best_bid:
                best, best_bid = rule, bid
    return best


def state_bearing(step: int, bits: str):
    """Return a world state of ``step`` that bears the observation ``bits`` out (its direction)."""
    from rmlgs_ros.conversions import state_to_ros
    north, east, south, west = (int(b) for b in bits[1:])
    light = (5 + east - west, 5 + north - south)
    goal = light if bits[0] == '1' else (19, 19)  # the emergency is heard, or not
    return state_to_ros(step, {'goal': goal, 'light': light, 'robots': [(5, 5)]})


def observe(node, step: int, bits: str) -> None:
    """Give LCS-C or the flat LCS the world's step: a state bearing ``bits`` out, then them."""
    from rmlgs_ros.conversions import bits_to_ros
    node.on_state(state_bearing(step, bits))
    node.on_input(bits_to_ros(step, bits))


def option_args(options):
    """Return the ``-p`` arguments of a run's ``experiment.*`` options (a dict of them)."""
    return [a for k, v in options.items() for a in ('-p', f'experiment.{k}:={v}')]


class System:
    """The five nodes (or, flat, three) and a probe on one executor."""

    def __init__(self, context, env_type, steps, seed, args=(), **options):
        # ROS 2 here, not at the top: the pure tests import this module without it.
        import rclpy
        from rmlgs_ros import contract as c
        from rmlgs_ros.conversions import performance_from_ros, population_from_ros
        from rmlgs_ros.nodes.base import make_executor
        from rmlgs_ros.nodes.factory import make_node
        self.options = Options(**options)  # the run's instruments: Experiment's keywords
        args = ['--ros-args', '-p', f'seed:={seed}', '-p', f'steps:={steps}',
                '-p', f'world.env_type:={env_type}', '-p', 'recorders:=1',
                *option_args(options), *args]
        kw = {'context': context, 'cli_args': args, 'use_global_arguments': False}
        self.kw = kw  # to build a node again (a restart)
        self.world, self.trainer, *lcs = (make_node(n, **kw) for n in self.options.nodes)
        self.lcs = dict(zip(self.options.lcs_names, lcs))
        self.probe = rclpy.create_node('probe', context=context)
        self.records, self.performance, self.lines = [], [], []
        self.populations = {name: [] for name in self.lcs}  # each LCS's samples, as they came
        for name in self.lcs:
            c.subscribe(self.probe, c.lcs_topic(name, 'population'),
                        lambda m, name=name: self.populations[name].append(
                            population_from_ros(m, name)))
        c.subscribe(self.probe, c.STEP_RECORD, self.on_record)
        for topic in (c.OBSERVATION, c.WORLD_STATE, c.APPLIED):  # as the monitor does
            c.subscribe(self.probe, topic, lambda m: None)
        c.subscribe(self.probe, c.PERFORMANCE_DATA,
                    lambda m: self.performance.append(performance_from_ros(m)))
        c.subscribe(self.probe, c.PERFORMANCE, lambda m: self.lines.append(m.data))
        self.nodes = [self.world, self.trainer, *self.lcs.values(), self.probe]
        self.executor = make_executor(context)
        for node in self.nodes:
            self.executor.add_node(node)

    def on_record(self, msg):
        """Keep the record of the next step (a fuzzer sends forged ones too)."""
        try:
            record = check_record(json.loads(msg.data), options=self.options)
        except ValueError:
            return
        if record['step'] == len(self.records):
            self.records.append(record)

    def run(self, steps, timeout=None):
        """Spin until ``steps`` records and the last performance messages (data, line) arrived."""
        timeout = timeout or max(60.0, steps / 20)  # 20 steps/s: a busy machine, its slowest

        def done():
            return len(self.records) >= steps and self.performance \
                and self.performance[-1]['step'] >= steps - 1 \
                and len(self.lines) >= len(self.performance)
        return spin_until(self.executor, done, timeout)

    def close(self):
        """Destroy everything."""
        self.executor.shutdown()
        for node in self.nodes:
            node.destroy_node()


def core_run(env_type, steps, seed, **options):
    """Return the same run in the pure core, without ROS: its records and the Experiment."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed, options=Options(**options))
    records = [experiment.step() for _ in range(steps)]
    for record in records:
        record.pop('outcome', None)
    return records, experiment


def core_records(env_type, steps, seed, **options):
    """Return the records of the same run in the pure core, without ROS."""
    return core_run(env_type, steps, seed, **options)[0]


def core_rows(env_type, steps, seed, **options):
    """Return the same run's rows from the pure core."""
    experiment = Experiment(WorldConfig(env_type=env_type), seed=seed, options=Options(**options))
    return [[str(v) for v in step_row(experiment.step())] for _ in range(steps)]


def leftovers(tag):
    """Return the pids of processes whose environment carries ``tag``."""
    pids = []
    for pid in filter(str.isdigit, os.listdir('/proc')):
        try:
            with open(f'/proc/{pid}/environ', 'rb') as f:
                if tag.encode() in f.read():
                    pids.append(int(pid))
        except OSError:
            continue
    return pids


def command_of(pid: int) -> str:
    """Return a process's command line (cut at 200 characters), to name it in a failure."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            return f.read().replace(b'\0', b' ').decode(errors='replace').strip()[:200]
    except OSError:
        return f'{pid} (ended)'


def supervisor(tmp_path, *args, bin_dir=BIN, **popen):
    """Start the supervisor of ``bin_dir`` with a tag in its environment; return (process, tag)."""
    tag = f'RMLGS_TEST_TAG={uuid.uuid4().hex}'
    env = {**os.environ, tag.split('=')[0]: tag.split('=')[1]}
    cmd = [os.path.join(bin_dir, 'supervisor'), '--isolated', '--report-dir', str(tmp_path),
           '--progress', '0', *args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, **popen)
    return proc, tag


def read_until(proc, text, seconds):
    """Read a process's output lines until one holds ``text`` (or ``seconds``); return them."""
    lines, end = [], deadline(seconds)
    while select.select([proc.stdout], [], [], max(end - time.monotonic(), 0))[0]:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
        if text in line:
            break
    return lines


def started(proc, tmp_path, text='all 5 nodes discovered', seconds=60):
    """Read a supervisor's output until ``text``; return the lines, or fail saying what it did."""
    lines = read_until(proc, text, seconds)
    if not lines or text not in lines[-1]:
        raise AssertionError(f'no "{text}" within {timeout(seconds):g} s: {"".join(lines)}\n'
                             f'{diagnosis(tmp_path, proc)}')
    return lines


def diagnosis(tmp_path, proc, lines=12) -> str:
    """
    Say what a supervised run in ``tmp_path`` did, to explain a failure.

    The supervisor ``proc`` is killed (its nodes die with it); its last output, the events and
    each node's last log lines are returned.
    """
    proc.kill()
    try:
        out = proc.communicate(timeout=timeout(30))[0] or ''
    except (subprocess.TimeoutExpired, ValueError):
        out = ''
    parts = ['supervisor: ' + '\n'.join(out.splitlines()[-lines:])]
    for folder in sorted(tmp_path.iterdir()) if tmp_path.is_dir() else ():
        try:
            with open(folder / 'steps.csv') as f:
                parts.append(f'{folder.name}: {sum(1 for _ in f) - 1} rows in steps.csv')
        except OSError:
            pass
        logs = folder / 'logs'
        names = sorted(os.listdir(logs)) if logs.is_dir() else []
        for name in ['events.csv', *(os.path.join('logs', n) for n in names)]:
            try:
                with open(folder / name, errors='replace') as f:
                    text = f.read().splitlines()[-lines:]
            except OSError:
                continue
            parts.append(f'{name}:\n' + '\n'.join(t[:240] for t in text))
    return '\n'.join(parts)


def finish(proc, tmp_path, seconds) -> str:
    """Wait for a supervisor to end; return its output, or fail saying what its run did."""
    try:
        return proc.communicate(timeout=timeout(seconds))[0]
    except subprocess.TimeoutExpired:
        raise AssertionError(f'the supervisor did not end within {timeout(seconds)} s\n'
                             f'{diagnosis(tmp_path, proc)}') from None


def row_count(folder) -> int:
    """Return the number of step rows in ``folder``'s steps.csv (0 before it is there)."""
    try:
        with open(Path(folder) / 'steps.csv', 'rb') as f:
            return max(sum(1 for _ in f) - 1, 0)
    except OSError:
        return 0


def wait_rows(tmp_path, rows, proc=None, seconds=90):
    """
    Wait until the only report folder under ``tmp_path`` has ``rows`` rows; return it.

    A failure explains itself with the ``diagnosis`` of the supervisor ``proc``, if given.
    """
    def folder():
        dirs = os.listdir(tmp_path) if tmp_path.is_dir() else []
        return dirs and row_count(tmp_path / dirs[0]) >= rows and tmp_path / dirs[0]
    return wait_for(folder, seconds, f'{rows} rows in steps.csv',
                    (lambda: diagnosis(tmp_path, proc)) if proc else str)


def report_rows(tmp_path):
    """Return the step rows of the only report folder under ``tmp_path``."""
    (folder,) = [tmp_path / d for d in os.listdir(tmp_path)]
    with open(folder / 'steps.csv') as f:
        return folder, list(csv.reader(f))[1:]


def source_of(name: str):
    """Return the file of the package's or the tests' module ``name``; None for another's."""
    parts = name.split('.')
    if parts[0] == 'rmlgs_ros':
        found = [p for p in (ROOT.joinpath(*parts).with_suffix('.py'),
                             ROOT.joinpath(*parts, '__init__.py')) if p.is_file()]
    else:
        found = [p for p in [ROOT / 'test' / f'{name}.py'] if len(parts) == 1 and p.is_file()]
    return found[0] if found else None


def imported(statements) -> set:
    """Return the modules that the import ``statements`` import, and the packages they are in."""
    names = set()
    for node in statements:
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            names.add(node.module)
            names.update(f'{node.module}.{a.name}' for a in node.names
                         if source_of(f'{node.module}.{a.name}'))
    return {'.'.join(n.split('.')[:i]) for n in names for i in range(1, n.count('.') + 2)}


_UNAVAILABLE = {}


def unavailable(name: str) -> bool:
    """Whether importing ``name`` needs a module of the distribution or not installed (or ours)."""
    if name not in _UNAVAILABLE:
        _UNAVAILABLE[name] = False  # while it is read: an import circle adds nothing
        path, top = source_of(name), name.split('.')[0]
        _UNAVAILABLE[name] = any(map(unavailable, imported(ast.parse(path.read_text()).body))) \
            if path else top != 'rmlgs_ros' and (
                top in DISTRO_MODULES or importlib.util.find_spec(top) is None)
    return _UNAVAILABLE[name]


def needs_ros(path) -> bool:
    """
    Whether the test module ``path`` needs what a Python without ROS 2 lacks, read with ``ast``.

    It does if it imports, anywhere in it, a module of the distribution (``DISTRO_MODULES``) or
    one that is not installed, itself or through the package's and the tests' modules (what those
    import at their top); or a helper that runs ROS 2 (``ROS_HELPERS``); or it is marked colcon
    (it builds the package and runs the built executables). The other modules' results do not
    depend on the distribution.
    """
    tree = ast.parse(Path(path).read_text())
    statements = [n for n in ast.walk(tree) if isinstance(n, (ast.Import, ast.ImportFrom))]
    helpers = {a.name for n in statements if isinstance(n, ast.ImportFrom)
               and n.module == 'helpers' for a in n.names}
    colcon = any(isinstance(n, ast.Attribute) and n.attr == 'colcon' and
                 ast.unparse(n.value) == 'pytest.mark' for n in ast.walk(tree))
    return colcon or bool(helpers & ROS_HELPERS) or any(map(unavailable, imported(statements)))
