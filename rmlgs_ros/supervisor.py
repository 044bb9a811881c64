"""
The supervisor: runs one whole RMLGS experiment without launch files (the main job).

It takes a ROS domain of its own, starts the five nodes (each its own process, from the
installed executables, with the package's parameter file; or all in this process on one
executor with ``--in-process``), waits until all are discovered, shows progress, writes the run's
report, prints a summary and stops every node cleanly: SIGINT, then SIGTERM, then SIGKILL, on
Ctrl-C too.
"""

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from typing import Optional

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.utilities import remove_ros_args
from rmlgs_ros.contract import LCS_NAMES
from rmlgs_ros.conversions import performance_line
from rmlgs_ros.core.reinforcement import MEASURES
from rmlgs_ros.core.world import ENV_TYPES, WorldConfig
from rmlgs_ros.isolation import DomainLock, isolated_env
from rmlgs_ros.monitor import Monitor
from rmlgs_ros.nodes.common import ConfigError, make_executor, SPIN_TIMEOUT
from rmlgs_ros.report.writer import run_name, RunReport
import yaml

PACKAGE = 'rmlgs_ros'
NODES = ('world', 'trainer', *LCS_NAMES)
STOP_WAIT = (5.0, 3.0)  # seconds after SIGINT, then after SIGTERM, before the next signal
RESTART_DELAY, MAX_RESTART_DELAY = 0.5, 8.0  # seconds; doubled after each restart of a node
DRAIN_WAIT = 2.0  # seconds to wait, after the last step, for the trainer's last messages


def share_file(*parts) -> str:
    """Return a file of the package's share folder (installed, or in the source checkout)."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_share_directory
        candidates.append(os.path.join(get_package_share_directory(PACKAGE), *parts))
    except (ImportError, LookupError, ValueError, OSError):
        pass
    candidates.append(os.path.join(sys.prefix, 'share', PACKAGE, *parts))
    candidates.append(os.path.join(os.path.dirname(__file__), '..', *parts))
    for path in candidates:
        if os.path.exists(path):
            return os.path.abspath(path)
    raise FileNotFoundError(f'{os.path.join(*parts)} not found in {candidates}')


def find_executable(name: str) -> str:
    """Return the installed executable ``name``: lib/rmlgs_ros/ (ROS), or beside this one."""
    candidates = []
    try:
        from ament_index_python.packages import get_package_prefix
        candidates.append(os.path.join(get_package_prefix(PACKAGE), 'lib', PACKAGE, name))
    except (ImportError, LookupError, ValueError, OSError):
        pass
    candidates += [os.path.join(os.path.dirname(os.path.abspath(sys.argv[0])), name),
                   os.path.join(os.path.dirname(sys.executable), name)]
    for path in candidates:
        if os.path.isfile(path) and os.access(path, os.X_OK):
            return path
    found = shutil.which(name)
    if found:
        return found
    raise FileNotFoundError(f'executable {name} not found in {candidates}')


def parse_args(argv):
    """Parse the command line (ROS arguments removed)."""
    parser = argparse.ArgumentParser(
        prog='supervisor', description='Run an RMLGS experiment: world, LCS-C, LCS-1, LCS-2 and '
        'trainer, each its own process (or all in this one), in a ROS domain of its own.')
    parser.add_argument('--env-type', type=int, default=1, choices=sorted(ENV_TYPES),
                        help='1: one robot, fixed start; 2: one robot, random start; '
                        '3: three robots, fixed starts; 4: three robots, random (default 1)')
    parser.add_argument('--steps', type=int, default=2000, help='steps to run (default 2000)')
    parser.add_argument('--seed', type=int, default=0, help="the run's seed (default 0)")
    parser.add_argument('--in-process', action='store_true',
                        help='run every node in this process, on one executor')
    parser.add_argument('--params-file', help='parameter file (default: the installed '
                        'config/rmlgs.yaml)')
    parser.add_argument('--report-dir', default='runs',
                        help='where the report folder goes (default ./runs)')
    parser.add_argument('--domain-id', type=int, help='ROS domain ID (default: the lowest free)')
    parser.add_argument('--discovery', choices=('localhost', 'subnet'), default='localhost',
                        help='DDS discovery range (default localhost)')
    parser.add_argument('--nodes', default=','.join(NODES),
                        help='the nodes this supervisor starts; the others are expected from '
                        'elsewhere, e.g. another host (default: all five)')
    parser.add_argument('--namespace', help="the run's ROS namespace (default: one of its own, "
                        '/rmlgs_<pid>_<domain>); nodes started elsewhere must use it too')
    parser.add_argument('--discovery-timeout', type=float, default=30.0,
                        help='seconds to wait for every node to appear (default 30)')
    parser.add_argument('--stall-timeout', type=float, default=30.0,
                        help='seconds without a new step before the run fails (default 30)')
    parser.add_argument('--max-restarts', type=int, default=5,
                        help='restarts of one node before the run fails (default 5)')
    parser.add_argument('--checkpoint-period', type=int, default=50,
                        help='LCS cycles between rule-store checkpoints (default 50)')
    parser.add_argument('--no-figures', action='store_true',
                        help="don't draw the figures of the report at the end")
    parser.add_argument('--live', type=int, nargs='?', const=1, metavar='EVERY',
                        help='show the world in the terminal, every EVERY steps (default 1)')
    parser.add_argument('--progress', type=float, default=1.0,
                        help='seconds between progress lines (0: none; default 1)')
    args = parser.parse_args(argv)
    if args.steps < 1:
        parser.error('--steps must be at least 1')
    if args.live:
        args.progress = 0  # the live view shows the progress; lines would scroll it away
    args.nodes = [n for n in args.nodes.split(',') if n]
    unknown = sorted(set(args.nodes) - set(NODES))
    if unknown:
        parser.error(f'--nodes: unknown node(s) {", ".join(unknown)}; they are {", ".join(NODES)}')
    return args


def run_parameters(args, params_file: str, report: RunReport) -> str:
    """
    Write the run's own parameter file into the report: the given one plus this run's settings.

    Each node's settings go in its own ``/**/<node>`` section (on the command line, ``-p`` would
    lose to a node section of the file).
    """
    with open(params_file) as f:
        params = yaml.safe_load(f)
    if not isinstance(params, dict):
        raise ValueError(f'{params_file}: not a ROS 2 parameter file')

    def section(name):
        return params.setdefault(f'/**/{name}', {}).setdefault('ros__parameters', {})
    params.setdefault('/**', {}).setdefault('ros__parameters', {})['seed'] = args.seed
    section('world').update({'world.env_type': args.env_type, 'steps': args.steps,
                             'recorders': 1})
    # Checkpoints: a node that is restarted goes on from where it was.
    for name in NODES:
        folder = 'rules' if name in LCS_NAMES else 'state'
        section(name).update({'checkpoint.path': report.path(folder, name + '.json'),
                              'checkpoint.resume': True})
        if name in LCS_NAMES:
            section(name)['checkpoint.period'] = args.checkpoint_period
    path = report.path('parameters.yaml')
    with open(path, 'w') as f:
        yaml.safe_dump(params, f, sort_keys=False)
    return path, section('world')


def node_arguments(name: str, params_file: str, namespace: str) -> list:
    """Return the ROS arguments of one node of the run."""
    return ['--ros-args', '-r', f'__node:={name}', '-r', f'__ns:={namespace}',
            '--params-file', params_file]


class Children:
    """The node processes of a run, each in its own process group."""

    def __init__(self, env: dict, logs: str):
        self.env, self.logs = env, logs
        self.procs, self.argv = {}, {}

    def start(self, name: str, argv: Optional[list] = None) -> None:
        """Start one node (again, with the same arguments, when ``argv`` is None)."""
        argv = self.argv.setdefault(name, argv)
        log = open(os.path.join(self.logs, f'{name}.log'), 'ab')
        self.procs[name] = subprocess.Popen([find_executable(name), *argv], env=self.env,
                                            stdin=subprocess.DEVNULL, stdout=log,
                                            stderr=subprocess.STDOUT, start_new_session=True)
        log.close()

    def exited(self) -> dict:
        """Return {name: exit code} of the nodes that are no longer running."""
        return {n: p.returncode for n, p in self.procs.items() if p.poll() is not None}

    def stop(self) -> dict:
        """Stop every node: SIGINT, then SIGTERM, then SIGKILL; return how each ended."""
        how = {}
        for sig, wait in ((signal.SIGINT, STOP_WAIT[0]), (signal.SIGTERM, STOP_WAIT[1]),
                          (signal.SIGKILL, 5.0)):
            running = [n for n, p in self.procs.items() if p.poll() is None]
            for name in running:
                try:
                    os.killpg(self.procs[name].pid, sig)
                except ProcessLookupError:
                    pass
                how[name] = sig.name
            deadline = time.monotonic() + wait
            for name in running:
                try:
                    self.procs[name].wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    pass
        return how


def print_summary(summary: dict, out=sys.stdout) -> None:
    """Print the final measures as a table."""
    print(f'RMLGS run: env type {summary["env_type"]}, {summary["steps_done"]}/'
          f'{summary["steps"]} steps, seed {summary["seed"]}, {summary["mode"]}, '
          f'{summary["steps_per_second"]:.0f} steps/s', file=out)
    print(f'  {"":7} {"all":>7} {"last50":>7} {"responses":>10} {"first perfect block":>20}',
          file=out)
    for name in MEASURES:
        p = summary['performance'][name]
        first = summary['first_perfect_block'][name]
        print(f'  {name:7} {p["cumulative"] or 0:7.3f} {p["last_block"] or 0:7.3f} '
              f'{p["responses"]:>10} {"-" if first is None else first:>20}', file=out)
    rate = summary['catch_rate']
    print(f'  episodes {summary["episodes"]}, caught {summary["caught"]}'
          f' ({0 if rate is None else 100 * rate:.1f}%); report: {summary["report"]}', file=out)


def run_experiment(args, log=print) -> int:
    """Run one experiment; return the exit status (0: every step done)."""
    params_file = args.params_file or share_file('config', 'rmlgs.yaml')
    lock = DomainLock(args.domain_id)
    try:
        domain = lock.acquire()
    except RuntimeError as e:
        print(f'error: {e}', file=sys.stderr)
        return 2
    env = isolated_env(domain, args.discovery == 'localhost')
    os.environ.update({k: v for k, v in env.items() if k.startswith('ROS_')})
    mode = 'in-process' if args.in_process else 'processes'
    folder = os.path.join(args.report_dir, run_name(args.env_type, args.seed))
    report = RunReport(folder, {'env_type': args.env_type, 'steps': args.steps,
                                'seed': args.seed, 'mode': mode, 'domain_id': domain,
                                'params_file': params_file})
    try:
        params_file, world_params = run_parameters(args, params_file, report)
    except (OSError, ValueError, yaml.YAMLError) as e:
        print(f'error: {e}', file=sys.stderr)
        report.finish({'failure': str(e)})
        lock.release()
        return 2
    # A namespace of its own too: even a run that ignores the domain lock cannot mix in.
    namespace = args.namespace or f'/rmlgs_{os.getpid()}_{domain}'
    context = rclpy.Context()
    context.init(domain_id=domain)
    monitor = Monitor(report, context=context, namespace=namespace)
    if args.live:
        from rmlgs_ros.report.live import LiveView
        defaults = WorldConfig()
        monitor.live = LiveView(world_params.get('world.width', defaults.width),
                                world_params.get('world.height', defaults.height),
                                every=args.live)
    # Its own node alone is not on the step loop's path: the plain executor is enough for it
    # (with the EventsExecutor it now and then missed every record of a run).
    executor = make_executor(context) if args.in_process \
        else SingleThreadedExecutor(context=context)
    executor.add_node(monitor)
    children, nodes = Children(env, report.path('logs')), []
    status, failure, started = 1, None, time.monotonic()
    try:
        log(f'domain {domain}, {mode}, report {folder}')
        if args.in_process:
            from rmlgs_ros.nodes.lcs_node import LcsNode
            from rmlgs_ros.nodes.trainer_node import TrainerNode
            from rmlgs_ros.nodes.world_node import WorldNode
            make = {'world': WorldNode, 'trainer': TrainerNode,
                    **{n: (lambda n: lambda **kw: LcsNode(n, **kw))(n) for n in LCS_NAMES}}
            for name in args.nodes:
                argv = node_arguments(name, params_file, namespace)
                nodes.append(make[name](context=context, use_global_arguments=False,
                                        cli_args=argv))
                executor.add_node(nodes[-1])
        else:
            for name in args.nodes:
                children.start(name, node_arguments(name, params_file, namespace))
        failure = wait_for_nodes(monitor, executor, children, args.discovery_timeout)
        if failure is None:
            log(f'all {len(NODES)} nodes discovered')
            started = time.monotonic()
            failure = follow(monitor, executor, children, args, log, report)
        status = 0 if failure is None else 1
    except KeyboardInterrupt:
        failure, status = 'interrupted', 130
    except ConfigError as e:  # an invalid parameter of an in-process node
        failure, status = str(e), 2
    finally:
        elapsed = time.monotonic() - started
        for node in nodes:
            node.close()
        stopped = children.stop()
        summary = {'env_type': args.env_type, 'steps': args.steps, 'steps_done': monitor.steps,
                   'seed': args.seed, 'mode': mode, 'domain_id': domain, 'report': folder,
                   'elapsed_s': elapsed, 'steps_per_second': monitor.steps / max(elapsed, 1e-9),
                   'first_perfect_block': monitor.first_perfect, 'failure': failure,
                   'stopped_with': stopped, 'restarts': monitor.restarts,
                   'trainer_performance': monitor.trainer_performance,
                   'refused_messages': monitor.refused,
                   **monitor.program.summary()}
        report.finish(summary)
        for node in nodes + [monitor]:
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        context.try_shutdown()
        lock.release()
    if failure:
        print(f'error: {failure}', file=sys.stderr)
    print_summary(summary)
    if not args.no_figures and monitor.steps:
        draw_figures(folder)
    return status


def draw_figures(folder: str) -> None:
    """Draw the report's figures (the ``figures`` command does the same later)."""
    try:
        from rmlgs_ros.report.figures import make_figures
        paths = make_figures(folder)
    except (ImportError, ValueError, OSError) as e:
        print(f'figures not drawn: {e}', file=sys.stderr)
        return
    print(f'  figures: {", ".join(os.path.basename(p) for p in paths)} in '
          f'{os.path.dirname(paths[0]) if paths else folder}')


def missing_nodes(monitor) -> list:
    """Return the nodes of the run that are not in the graph."""
    ns = monitor.get_namespace()
    present = {n for n, node_ns in monitor.get_node_names_and_namespaces() if node_ns == ns}
    return [n for n in NODES if n not in present]


def wait_for_nodes(monitor, executor, children, timeout):
    """Spin until every node is in the graph; return None, or why not."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        missing = missing_nodes(monitor)
        if not missing:
            return None
        dead = children.exited()
        if dead:
            return 'node(s) exited before the run began: ' + \
                ', '.join(f'{n} (exit {c})' for n, c in dead.items())
    return f'node(s) never appeared within {timeout:.0f} s: {", ".join(missing)}'


def follow(monitor, executor, children, args, log, report):
    """Spin until every step is recorded, restarting nodes that die; return None or why not."""
    next_progress = time.monotonic() + args.progress
    monitor.last_record_at = time.monotonic()
    restart_at = {}
    while monitor.steps < args.steps:
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
        now = time.monotonic()
        for name, code in children.exited().items():
            if name in restart_at:
                continue
            count = monitor.restarts.get(name, 0)
            if count >= args.max_restarts:
                return f'{name} died {count + 1} times (last exit {code}): not restarted again'
            delay = min(RESTART_DELAY * 2 ** count, MAX_RESTART_DELAY)
            monitor.restarts[name] = count + 1
            restart_at[name] = now + delay
            report.event(monitor.steps, name, 'died', f'exit {code}')
            log(f'{name} died (exit {code}) at step {monitor.steps}: restart {count + 1} of '
                f'{args.max_restarts} in {delay:.1f} s')
        for name in [n for n, t in restart_at.items() if now >= t]:
            del restart_at[name]
            children.start(name)
            report.event(monitor.steps, name, 'restarted')
            monitor.last_record_at = now
        if now - monitor.last_record_at > args.stall_timeout:
            missing = missing_nodes(monitor)
            return (f'no step for {args.stall_timeout:.0f} s at step {monitor.steps}'
                    + (f'; gone: {", ".join(missing)}' if missing else ''))
        if args.progress and now >= next_progress:
            next_progress = now + args.progress
            log(performance_line(monitor.steps, monitor.program.summary()))
    deadline = time.monotonic() + DRAIN_WAIT  # the trainer's last figures, the last episodes
    while time.monotonic() < deadline and not monitor.drained(args.steps):
        executor.spin_once(timeout_sec=SPIN_TIMEOUT)
    if not monitor.drained(args.steps):
        log(f'warning: the last episodes or figures did not arrive within {DRAIN_WAIT:.0f} s')
    return None


def main(argv=None):
    """Run the supervisor (``ros2 run rmlgs_ros supervisor --help``)."""
    args = parse_args(remove_ros_args(sys.argv if argv is None else argv)[1:])
    return run_experiment(args, log=lambda line: print(line, flush=True))
