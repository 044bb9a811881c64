"""
The supervisor: runs one whole RMLGS experiment without launch files (the main job).

It runs in the environment's ROS domain (``ROS_DOMAIN_ID``) and discovery range, in the root
namespace, so ``ros2 topic echo /performance`` from another terminal shows the run; with
``--isolated`` it takes a free domain of its own, localhost discovery and a namespace of its own
(tests, benchmarks, runs side by side). It starts the five nodes (each its own process, from the
installed executables, with the run's parameter file; or all in this process on one executor
with ``--in-process``), waits until all are discovered, shows progress, writes the run's report
(and with ``--record`` a rosbag2 bag of its topics), prints a summary and stops every node
cleanly: SIGINT, then SIGTERM, then SIGKILL, on Ctrl-C too.

``--architecture flat`` runs the world, the trainer and one LCS node, ``flat``, instead of the
three; ``--schedule modular --pretrain-steps N`` and ``--credit bucket_brigade`` run the other
instruments of issue 9 (every node reads them as its ``experiment.*`` parameters).

Starting, respawning and stopping processes live in ``rmlgs_ros.supervisor.processes``; here is the
orchestration: every resource is entered on one ``contextlib.ExitStack``, so each is released
once, in reverse order, however the run ends.
"""

import argparse
import contextlib
import math
import os
import sys
import time

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.utilities import remove_ros_args
from rmlgs_ros.contract import GRANT_QOS, GRANT_REPEAT, LCS_NAMES, RECORDED
from rmlgs_ros.conversions import grant_to_ros
from rmlgs_ros.core.reinforcement import performance_line, ReinforcementProgram
from rmlgs_ros.core.roles import ARCHITECTURES, CREDITS, FLAT, Options, SCHEDULES
from rmlgs_ros.core.world import ENV_TYPES, WorldConfig
from rmlgs_ros.lifecycle import EXIT_CONFIG, EXIT_IO, StopRequest
from rmlgs_ros.nodes.base import make_executor, spin_for
from rmlgs_ros.nodes.graph import names_taken, NEWCOMER_AGE
from rmlgs_ros.nodes.parameters import ConfigError
from rmlgs_ros.report.writer import ReportWriteError, run_name, RunReport
from rmlgs_ros.supervisor.isolation import transports_after_crash
from rmlgs_ros.supervisor.monitor import Monitor
from rmlgs_ros.supervisor.processes import find_executable, Process, Respawn, stop_all
from rmlgs_ros.supervisor.settings import (node_arguments, PACKAGE, ros_settings, run_parameters,
                                           SetupError, share_file)
from std_msgs.msg import UInt32MultiArray
import yaml

NODES = ('world', 'trainer', *LCS_NAMES)  # the hierarchy's run
BAG_QUIET = 0.5  # seconds without a message after the last step: the bag holds it all
DRAIN_WAIT = 2.0  # seconds to wait, after the last step, for the trainer's last messages
# The monitor lets the world run at most GRANT_WINDOW steps ahead of the records it logged (the
# record topic keeps 1000), renewed every GRANT_EVERY steps: a starved supervisor holds the run
# back instead of losing a record and stalling.
GRANT_WINDOW, GRANT_EVERY = 500, 50
GRAPH_WAIT = 3.0  # seconds the graph is watched for another run before this one starts


class Interrupted(Exception):
    """SIGINT or SIGTERM came (exit 128 + the signal)."""


def parse_args(argv):
    """Parse the command line (ROS arguments removed)."""
    parser = argparse.ArgumentParser(
        prog='supervisor', description='Run an RMLGS experiment: world, LCS-C, LCS-1, LCS-2 and '
        'trainer, each its own process (or all in this one), in the ROS domain of the '
        'environment (or, with --isolated, in one of its own).')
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
    parser.add_argument('--record', action='store_true',
                        help="record the run's topics as a rosbag2 bag (MCAP) in the report")
    parser.add_argument('--isolated', action='store_true',
                        help='a free ROS domain of its own (1-101, held by a lock file), '
                        'localhost discovery and a namespace of its own: for tests, '
                        'benchmarks and runs side by side')
    parser.add_argument('--domain-id', type=int, help='ROS domain ID (default: ROS_DOMAIN_ID, '
                        'else 0; with --isolated the lowest free)')
    parser.add_argument('--discovery', choices=('localhost', 'subnet'),
                        help="DDS discovery range (default: the environment's; with "
                        '--isolated localhost)')
    parser.add_argument('--nodes',
                        help='the nodes this supervisor starts; the others are expected from '
                        'elsewhere, e.g. another host (default: all of the run, five; with '
                        '--architecture flat world,trainer,flat)')
    parser.add_argument('--architecture', choices=ARCHITECTURES, default='hierarchy',
                        help='hierarchy: LCS-C, LCS-1, LCS-2 (default); flat: one LCS node, '
                        '5-bit message -> 4 move flags and a speed bit')
    parser.add_argument('--schedule', choices=SCHEDULES, default='holistic',
                        help='holistic: all learn at once (default); modular: LCS-1 and LCS-2 '
                        'learn alone for --pretrain-steps steps, then LCS-C with them frozen')
    parser.add_argument('--pretrain-steps', type=int, default=1000,
                        help="steps of the modular schedule's first phase (default 1000)")
    parser.add_argument('--credit', choices=CREDITS, default='immediate',
                        help='immediate: the trainer pays every LCS (default); bucket_brigade: '
                        'LCS-1 or LCS-2 pays its bid to LCS-C, the trainer pays only the LCS '
                        'that moved')
    parser.add_argument('--namespace', help="the run's ROS namespace (default /; with "
                        '--isolated /rmlgs_<pid>_<domain>); nodes started elsewhere must use '
                        'it too')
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
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error('--domain-id must be 0 to 232')
    if args.namespace is not None:
        args.namespace = '/' + args.namespace.strip('/')
    if args.live:
        args.progress = 0  # the live view shows the progress; lines would scroll it away
    try:
        args.options = Options(args.architecture, args.schedule, args.credit,
                               args.pretrain_steps)
    except ValueError as e:
        parser.error(str(e).replace('parameter ', '--', 1).replace('_', '-', 1))
    nodes = args.options.nodes
    args.nodes = [n for n in (args.nodes or ','.join(nodes)).split(',') if n]
    unknown = sorted(set(args.nodes) - set(nodes))
    if unknown:
        parser.error(f'--nodes: unknown node(s) {", ".join(unknown)}; they are {", ".join(nodes)}')
    return args


def print_summary(summary: dict, out=sys.stdout) -> None:
    """Print the final measures as a table."""
    print(f'RMLGS run: env type {summary["env_type"]}, {summary["steps_done"]}/'
          f'{summary["steps"]} steps, seed {summary["seed"]}, {summary["mode"]}, '
          f'{summary["steps_per_second"]:.0f} steps/s', file=out)
    print(f'  {"":7} {"all":>7} {"last50":>7} {"responses":>10} {"first perfect block":>20}',
          file=out)
    for name in summary['performance']:
        p = summary['performance'][name]
        first = summary['first_perfect_block'][name]
        print(f'  {name:7} {p["cumulative"] or 0:7.3f} {p["last_block"] or 0:7.3f} '
              f'{p["responses"]:>10} {"-" if first is None else first:>20}', file=out)
    rate = summary['catch_rate']
    print(f'  episodes {summary["episodes"]}, caught {summary["caught"]}'
          f' ({0 if rate is None else 100 * rate:.1f}%); report: {summary["report"]}', file=out)


class Run:
    """One experiment: its settings, its resources (on an ExitStack) and how it ended."""

    def __init__(self, args, log=print, stop: StopRequest = None):
        self.args, self.log, self.stop = args, log, stop or StopRequest()
        self.mode = 'in-process' if args.in_process else 'processes'
        self.run_nodes = args.options.nodes
        self.failure, self.status = None, 1
        self.domain = self.report = self.monitor = self.recorder = None
        self.folder = None
        self.processes, self.nodes, self.stopped = {}, [], {}
        self.started = self.ended = None
        self.summary, self.summary_error = None, None

    # --- the run ---------------------------------------------------------------------------

    def execute(self, stack: contextlib.ExitStack) -> int:
        """Run the experiment with every resource entered on ``stack``; return the exit status."""
        try:
            self._prepare(stack)
            self._start_nodes(stack)
            self.failure = self._wait_for_nodes()
            if self.failure is None:
                self.log(f'all {len(self.run_nodes)} nodes discovered')
                self.started = time.monotonic()
                self.failure = self._follow()
            self.status = 0 if self.failure is None else 1
        except Interrupted:
            self.failure, self.status = 'interrupted', 128 + self.stop.signum
        except (SetupError, ConfigError) as e:  # ConfigError: an in-process node's parameter
            self.failure, self.status = str(e), 2
        except ReportWriteError as e:
            self.failure, self.status = f'the run stopped: {e}', 1
        finally:
            self.ended = time.monotonic()
        return self.status

    def _variant(self) -> dict:
        """Return the run's instruments, as config.json and summary.json name them."""
        options = self.args.options
        return {'architecture': options.architecture, 'schedule': options.schedule,
                'credit': options.credit,
                'pretrain_steps': options.pretrain_steps if options.schedule == 'modular' else 0}

    def _prepare(self, stack: contextlib.ExitStack) -> None:
        args = self.args
        try:
            params_file = args.params_file or share_file('config', 'rmlgs.yaml')
            self.udp_profile = share_file('config', 'udp_localhost.xml')  # restarts (isolation)
        except FileNotFoundError as e:
            raise SetupError(str(e)) from None
        self.domain, self.env, self.namespace, hint, self.lock_fds = ros_settings(args, stack)
        os.environ.update({k: v for k, v in self.env.items() if k.startswith('ROS_')})
        self.folder = os.path.join(args.report_dir, run_name(args.env_type, args.seed))
        try:
            self.report = RunReport(self.folder, {
                'env_type': args.env_type, 'steps': args.steps, 'seed': args.seed,
                'mode': self.mode, 'domain_id': self.domain, 'namespace': self.namespace,
                'isolated': args.isolated, 'params_file': params_file,
                **self._variant()})
        except OSError as e:
            raise SetupError(f'cannot write the report folder {self.folder}: '
                             f'{e.strerror or e}') from None
        stack.callback(self._finish_report)  # after the nodes stopped (the stack is LIFO)
        try:
            self.params_file, world_params = run_parameters(args, params_file, self.report)
        except (OSError, ValueError, yaml.YAMLError) as e:
            raise SetupError(str(e)) from None
        context = rclpy.Context()
        context.init(domain_id=self.domain)
        stack.callback(context.try_shutdown)
        # Its own node alone is not on the step loop's path: the plain executor is enough for it.
        executor = make_executor(context) if args.in_process \
            else SingleThreadedExecutor(context=context)
        stack.callback(executor.shutdown)
        self.executor = executor
        self.monitor = Monitor(self.report, args.options, context=context,
                               namespace=self.namespace)
        stack.callback(self._destroy, self.monitor)
        if args.live:
            from rmlgs_ros.report.live import LiveView
            defaults = WorldConfig()
            self.monitor.live = LiveView(world_params.get('world.width', defaults.width),
                                         world_params.get('world.height', defaults.height),
                                         every=args.live)
        executor.add_node(self.monitor)
        self._refuse_if_taken()  # before it publishes anything where another run may be
        self._grants = self.monitor.create_publisher(UInt32MultiArray, RECORDED, GRANT_QOS)
        self._granted, self._granted_at = -GRANT_EVERY, -math.inf
        self._grant()
        if args.record:
            from rmlgs_ros.supervisor.recorder import Recorder
            try:
                self.recorder = Recorder(self.report.path('bag'), nodes=self.run_nodes,
                                         context=context, namespace=self.namespace)
            except (ImportError, OSError) as e:
                raise SetupError(f'--record: {e}') from None
            stack.callback(self.recorder.close)
            stack.callback(self._destroy, self.recorder)
            executor.add_node(self.recorder)
        where = f'domain {self.domain}' + (f', namespace {self.namespace}'
                                           if self.namespace != '/' else '')
        self.log(f'{where}, {self.mode}, report {self.folder}')
        self.log(f'watch it from another terminal: {hint}')

    def _refuse_if_taken(self) -> None:
        """Refuse to start where an RMLGS run is on the graph already (same domain, namespace)."""
        if self.args.isolated and self.args.namespace is None:
            return  # a domain held by a lock and a namespace of its own pid
        self._refuse(names_taken(self.monitor, [*self.args.nodes, 'supervisor'],
                                 wait=GRAPH_WAIT, until=self._check_stop))

    def _refuse(self, taken) -> None:
        if taken:
            raise SetupError(
                f'an RMLGS run is already on the graph in ROS domain {self.domain}, namespace '
                f'{self.namespace} ({", ".join(taken)}): use --isolated, or --namespace NS')

    def _check_stop(self) -> None:
        if self.stop.requested:
            raise Interrupted()

    def _start_nodes(self, stack: contextlib.ExitStack) -> None:
        args = self.args
        stack.callback(self._stop_processes)
        if args.in_process:
            from rmlgs_ros.nodes.lcs_node import LcsNode
            from rmlgs_ros.nodes.trainer_node import TrainerNode
            from rmlgs_ros.nodes.world_node import WorldNode
            make = {'world': WorldNode, 'trainer': TrainerNode,
                    **{n: (lambda n: lambda **kw: LcsNode(n, **kw))(n)
                       for n in (*LCS_NAMES, FLAT)}}
            for name in args.nodes:
                argv = node_arguments(name, self.params_file, self.namespace)
                node = make[name](context=self.executor.context, use_global_arguments=False,
                                  cli_args=argv)
                self.nodes.append(node)
                stack.callback(self._destroy, node, close=True)
                self.executor.add_node(node)
            return
        respawn = Respawn(respawn=True, max_retries=args.max_restarts,
                          fatal=(EXIT_CONFIG, EXIT_IO),
                          env=transports_after_crash(self.env, self.udp_profile))
        for name in args.nodes:
            self.processes[name] = Process(
                name, [find_executable(PACKAGE, name),
                       *node_arguments(name, self.params_file, self.namespace)],
                env=self.env, log_path=self.report.path('logs', f'{name}.log'), respawn=respawn,
                pass_fds=self.lock_fds)
            self.processes[name].start()

    def _grant(self) -> None:
        """
        Let the world run GRANT_WINDOW steps past the last record logged (reader 0).

        The last grant goes out again every GRANT_REPEAT seconds: the world only ever takes the
        highest, and a grant lost (or sent before the world listened) must not hold the run.
        """
        now = time.monotonic()
        if self.monitor.steps >= self._granted + GRANT_EVERY:
            self._granted = self.monitor.steps
        elif now - self._granted_at < GRANT_REPEAT:
            return
        self._granted_at = now
        self._grants.publish(grant_to_ros(0, self._granted + GRANT_WINDOW))

    def _spin(self) -> None:
        """Spin until the monitor takes a message (or SPIN_TIMEOUT), then look at the run."""
        self._check_stop()
        spin_for(self.executor, until=self.monitor.news())
        self._grant()

    def _wait_for_nodes(self):
        """Spin until every node is in the graph; return None, or why not."""
        timeout = self.args.discovery_timeout
        began = time.monotonic()
        deadline = began + timeout
        while time.monotonic() < deadline:
            self._spin()
            if not (self.args.isolated and self.args.namespace is None) \
                    and time.monotonic() - began < NEWCOMER_AGE:
                # Discovery under load can be slower than the first look: a name twice now is
                # another run's. Only while this run is young, as a node started by hand: an
                # older run that meets a newcomer goes on, and the newcomer refuses.
                ours = (*self.args.nodes, 'supervisor')
                self._refuse(names_taken(self.monitor, ours, wait=0, ours=ours))
            missing = missing_nodes(self.monitor, self.run_nodes)
            if not missing or self.monitor.steps:
                # A record came: the step loop runs, whatever the graph shows so far (a node's
                # name can take seconds longer to be seen than its topics, on Kilted).
                return None
            dead = {n: p.returncode for n, p in self.processes.items()
                    if p.returncode is not None}
            if dead:
                return 'node(s) exited before the run began: ' + \
                    ', '.join(f'{n} (exit {c})' for n, c in dead.items())
        return f'node(s) never appeared within {timeout:.0f} s: {", ".join(missing)}'

    def _follow(self):
        """Spin until every step is recorded, respawning nodes that die; return None or why not."""
        args, monitor, report = self.args, self.monitor, self.report
        next_progress = time.monotonic() + args.progress
        monitor.last_record_at = time.monotonic()
        while monitor.steps < args.steps:
            self._spin()
            now = time.monotonic()
            for name, process in self.processes.items():
                event = process.update(now)
                if event is None:
                    continue
                if event.what == 'gave up' and event.code in (EXIT_CONFIG, EXIT_IO):
                    return f'{name} exited {event.code}: {process.last_line()}'
                if event.what == 'gave up':
                    return (f'{name} died {process.retries + 1} times (last exit {event.code}): '
                            'not restarted again')
                if event.what == 'died':
                    report.event(monitor.steps, name, 'died', f'exit {event.code}')
                    self.log(f'{name} died (exit {event.code}) at step {monitor.steps}: restart '
                             f'{process.retries + 1} of {args.max_restarts} in '
                             f'{event.delay:.1f} s')
                else:
                    report.event(monitor.steps, name, 'restarted')
                    monitor.last_record_at = now
            if now - monitor.last_record_at > args.stall_timeout:
                missing = missing_nodes(monitor, self.run_nodes)
                return (f'no step for {args.stall_timeout:.0f} s at step {monitor.steps}'
                        + (f'; gone: {", ".join(missing)}' if missing else ''))
            if args.progress and now >= next_progress:
                next_progress = now + args.progress
                self.log(performance_line(monitor.steps, monitor.program.summary()))
        deadline = time.monotonic() + DRAIN_WAIT  # the trainer's last line, the last episodes

        def drained():  # the bag too: its last messages come after the monitor's
            # The last population samples, unless an LCS was restarted (its cycles differ then).
            restarted = any(p.retries for p in self.processes.values())
            return monitor.drained(args.steps) and (
                restarted or monitor.populations_drained()) and (
                self.recorder is None or (self.recorder.records >= args.steps
                                          and self.recorder.quiet(BAG_QUIET)))
        while time.monotonic() < deadline and not drained():
            self._spin()
        if not drained():
            self.log(f'warning: the last episodes, figures or bag messages did not arrive '
                     f'within {DRAIN_WAIT:.0f} s')
        return None

    # --- the end, in reverse order of the start (callbacks of the ExitStack) ---------------

    def _destroy(self, node, close: bool = False) -> None:
        if close:
            node.close()
        self.executor.remove_node(node)
        node.destroy_node()

    def _stop_processes(self) -> None:
        self.stopped = stop_all(self.processes.values())

    def _finish_report(self) -> None:
        """Write the summary (the nodes are stopped); say so if the disk refuses it."""
        monitor, started = self.monitor, self.started or self.ended or time.monotonic()
        elapsed = max((self.ended or time.monotonic()) - started, 0.0)
        steps = monitor.steps if monitor else 0
        self.summary = {
            'env_type': self.args.env_type, 'steps': self.args.steps, 'steps_done': steps,
            'seed': self.args.seed, 'mode': self.mode, **self._variant(),
            'domain_id': self.domain,
            'namespace': self.namespace if self.domain is not None else None,
            'report': self.folder, 'elapsed_s': elapsed,
            'steps_per_second': steps / max(elapsed, 1e-9),
            'first_perfect_block': monitor.first_perfect if monitor else {},
            'failure': self.failure, 'stopped_with': self.stopped,
            'restarts': {n: p.retries for n, p in self.processes.items() if p.retries},
            'trainer_performance': monitor.trainer_performance if monitor else None,
            'refused_messages': monitor.refused if monitor else 0,
            'disagreements': monitor.disagreements if monitor else 0,
            **(monitor.program if monitor else ReinforcementProgram()).summary()}
        if self.recorder is not None:
            self.summary['bag'] = self.recorder.path
        try:
            self.report.finish(self.summary)
        except ReportWriteError as e:
            self.summary_error = str(e)

    def conclude(self) -> None:
        """Print why the run failed (if it did), the summary and draw the figures."""
        if self.failure:
            print(f'error: {self.failure}', file=sys.stderr)
        if self.summary is None:
            return  # it never began: nothing to sum up
        if self.summary_error:
            print(f'error: summary.json not written: {self.summary_error}', file=sys.stderr)
        print_summary(self.summary)
        if not self.args.no_figures and self.summary['steps_done'] and not self.summary_error:
            draw_figures(self.folder)


def run_experiment(args, log=print) -> int:
    """Run one experiment; return the exit status (0: every step done; 130 after Ctrl-C)."""
    with StopRequest() as stop:
        run = Run(args, log, stop)
        with contextlib.ExitStack() as stack:
            run.execute(stack)
        run.conclude()
    return run.status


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


def missing_nodes(monitor, nodes=NODES) -> list:
    """Return the nodes of the run that are not in the graph."""
    ns = monitor.get_namespace()
    present = {n for n, node_ns in monitor.get_node_names_and_namespaces() if node_ns == ns}
    return [n for n in nodes if n not in present]


def main(argv=None):
    """Run the supervisor (``ros2 run rmlgs_ros supervisor --help``)."""
    args = parse_args(remove_ros_args(sys.argv if argv is None else argv)[1:])
    return run_experiment(args, log=lambda line: print(line, flush=True))
