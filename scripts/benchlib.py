"""What the benchmarks share: the command line, the machine line, supervisor runs, peak memory."""

import argparse
import contextlib
import glob
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time

from rmlgs_ros.supervisor.processes import Process, stop_all

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


class Arguments(argparse.ArgumentParser):
    """A benchmark's command line: ``--json``; if asked, ``--quick`` and ``--supervisor-args``."""

    def __init__(self, doc: str, quick: dict = None, supervisor: bool = False):
        super().__init__(description=doc.split('\n\n')[0].strip())
        self.quick = quick
        self.add_argument('--json', metavar='PATH', help='also write the results here as JSON')
        if quick:
            self.add_argument('--quick', action='store_true', help='smoke run: ' + ', '.join(
                f'{k.replace("_", "-")} {v}' for k, v in quick.items()))
        if supervisor:
            self.add_argument('--supervisor-args', default='', type=shlex.split,
                              help='more arguments for the supervisor, e.g. '
                              '"--checkpoint-period 0"')

    def parse_args(self, args=None, namespace=None):
        """Parse the command line; with ``--quick``, the smoke run's values."""
        parsed = super().parse_args(args, namespace)
        if self.quick and parsed.quick:
            vars(parsed).update(self.quick)
        return parsed


def write_json(path, data: dict) -> None:
    """Write the results to ``path`` (``--json``; nothing when it is None) and say where."""
    if path:
        with open(path, 'w') as f:
            json.dump(data, f, indent=1)
        print(f'results: {path}')


def machine() -> dict:
    """Return the machine, the Python and the code a benchmark runs on."""
    model = '?'
    with contextlib.suppress(OSError):
        with open('/proc/cpuinfo') as f:
            model = next((line.split(':', 1)[1].strip() for line in f
                          if line.startswith('model name')), model)
    return {'nproc': os.cpu_count(), 'cpu': model, 'python': platform.python_version(),
            'ros_distro': os.environ.get('ROS_DISTRO'), 'executable': sys.executable,
            'code': code_version()}


def code_version() -> str:
    """Return the checkout's commit, and which files differ from it (others edit too)."""
    try:
        head = subprocess.run(['git', '-C', ROOT, 'rev-parse', '--short', 'HEAD'],
                              capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(['git', '-C', ROOT, 'status', '--short', '--', 'rmlgs_ros',
                                'config'], capture_output=True, text=True,
                               check=True).stdout.split('\n')
    except (OSError, subprocess.CalledProcessError):
        return 'unknown'
    changed = [line[3:] for line in dirty if line.strip()]
    return head + (f' + uncommitted {", ".join(changed)}' if changed else '')


def announce(name: str, info: dict, rest: str) -> None:
    """Print the benchmark's first line (the machine, then ``rest``) and the code's line."""
    print(f'{name}: {info["nproc"]} CPUs ({info["cpu"]}), python {info["python"]}{rest}')
    print(f'code: {info["code"]}', flush=True)


def _status(pid: int, field: str):
    """Return the number of a field of /proc/<pid>/status (``VmHWM`` in kB, ``PPid``), or None."""
    try:
        with open(f'/proc/{pid}/status') as f:
            return next((int(line.split()[1]) for line in f if line.startswith(field + ':')), None)
    except (OSError, ValueError):
        return None


def alive(pid: int) -> bool:
    """Whether a process runs (a zombie, gone but not yet reaped, does not)."""
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except OSError:
        return False


def _name(pid: int) -> str:
    """Return a node's name from its command line (``__node:=name``), else the program's."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            argv = f.read().decode(errors='replace').split('\0')
    except OSError:
        return str(pid)
    nodes = [arg.split('=', 1)[1] for arg in argv if arg.startswith('__node:=')]
    script = len(argv) > 1 and 'python' in os.path.basename(argv[0])
    return nodes[0] if nodes else os.path.basename(argv[1] if script else argv[0])


def descendants(roots: set) -> set:
    """Return the processes under ``roots`` (their children, theirs, ...)."""
    children = {}
    for entry in filter(str.isdigit, os.listdir('/proc')):
        children.setdefault(_status(entry, 'PPid'), []).append(int(entry))
    found, todo = set(), list(roots)
    while todo:
        for child in children.get(todo.pop(), ()):
            if child not in found:
                found.add(child)
                todo.append(child)
    return found


class Peaks:
    """The peak memory (VmHWM) of processes, and with ``children`` of their descendants."""

    def __init__(self, children: bool = True):
        self.children, self.kb, self.names = children, {}, {}  # pid -> kB so far, its name
        self._tree, self._scanned = set(), 0.0

    def __call__(self, processes) -> None:
        """Note the peaks of ``processes`` (``Process``) and their descendants (found each s)."""
        roots = {p.popen.pid: p.name for p in processes if p.returncode is None}
        if self.children and time.monotonic() - self._scanned > 1.0:
            self._tree, self._scanned = descendants(set(roots)), time.monotonic()
        for pid in {*roots, *self._tree}:
            kb = _status(pid, 'VmHWM')
            if kb is not None:
                self.kb[pid] = max(self.kb.get(pid, 0), kb)
                self.names.setdefault(pid, roots.get(pid) or _name(pid))

    @property
    def mb(self) -> float:
        """Return the sum of the processes' peaks (MB)."""
        return sum(self.kb.values()) / 1024

    def by_name(self) -> dict:
        """Return name -> the highest peak of the processes of that name (kB)."""
        peak = {}
        for pid, kb in self.kb.items():
            peak[self.names[pid]] = max(kb, peak.get(self.names[pid], 0))
        return peak


def start(name: str, argv: list, env: dict = None, log_path: str = None) -> Process:
    """Start a child in a process group of its own; return it."""
    process = Process(name, argv, env=env, log_path=log_path, supervised=False)
    process.start()
    return process


def wait(main: Process, timeout: float, poll=None, others=()) -> int:
    """Wait for ``main`` (``poll`` every 0.1 s), stop it and ``others``; return its exit status."""
    deadline = time.monotonic() + timeout
    try:
        while main.returncode is None:
            if poll:
                poll([main, *others])
            if time.monotonic() > deadline:
                raise RuntimeError(f'{main.name} did not finish within {timeout:.0f} s')
            time.sleep(0.1)
    finally:
        stop_all([main, *others])
    return main.returncode


def start_supervisor(folder: str, steps: int, env_type: int, seed: int, extra=()) -> Process:
    """Start the supervisor, isolated, its report and output (supervisor.out) in ``folder``."""
    return start('supervisor', [
        os.path.join(os.path.dirname(sys.executable), 'supervisor'), '--isolated', '--steps',
        str(steps), '--env-type', str(env_type), '--seed', str(seed), '--report-dir', folder,
        '--progress', '0', *extra],
        log_path=os.path.join(folder, 'supervisor.out'))


def supervisor_run(steps: int, env_type: int, seed: int, timeout: float, extra=(), lcs=None,
                   poll=None) -> float:
    """
    Run the supervisor once, isolated, with ``extra`` arguments; return its steps per second.

    ``lcs``: ``lcs.*`` values for every LCS; ``poll``: see :func:`wait`. Its steps and robots are
    checked.
    """
    from rmlgs_ros.core.world import ENV_TYPES
    with tempfile.TemporaryDirectory(prefix='bench_') as tmp:
        log = os.path.join(tmp, 'supervisor.out')
        code = wait(start_supervisor(tmp, steps, env_type, seed, [
            *extra, *(f'--set=lcs.{k}={v}' for k, v in (lcs or {}).items())]), timeout, poll)
        summaries = glob.glob(os.path.join(tmp, '*', 'summary.json'))
        if code != 0 or len(summaries) != 1:
            with open(log) as f:
                raise RuntimeError(f'supervisor exited {code}:\n{f.read()[-2000:]}')
        with open(summaries[0]) as f:
            summary = json.load(f)
        with open(os.path.join(os.path.dirname(summaries[0]), 'steps.csv')) as f:
            f.readline()
            robots = f.readline().split(',')[3].count(':')
    if summary['steps_done'] != steps:
        raise RuntimeError(f'supervisor did {summary["steps_done"]} of {steps} steps')
    if robots != ENV_TYPES[env_type][0]:
        raise RuntimeError(f'env type {env_type} asked, the run had {robots} robot(s)')
    return summary['steps_per_second']
