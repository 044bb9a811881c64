"""
One experiment: it starts the run's nodes, follows the run and ends it, whatever happens.

Every resource is entered on one ``contextlib.ExitStack``, so each is released once, in reverse
order: the nodes stop (SIGINT, SIGTERM, SIGKILL), the summary is written and printed, the DDS ends.
"""

import contextlib
import faulthandler
import os
import shutil
import sys
import time
from typing import Optional

import rclpy
from rmlgs_ros.core.reinforcement import ReinforcementProgram
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.lifecycle import EXIT_CONFIG, EXIT_IO, StopRequest
from rmlgs_ros.nodes.base import make_executor, spin_for
from rmlgs_ros.nodes.graph import names_in_namespace, names_taken, NEWCOMER_AGE
from rmlgs_ros.nodes.parameters import ConfigError
from rmlgs_ros.report.writer import new_folder, ReportWriteError, run_name, RunReport
from rmlgs_ros.supervisor.grants import Grant
from rmlgs_ros.supervisor.isolation import transports_after_crash
from rmlgs_ros.supervisor.monitor import Monitor
from rmlgs_ros.supervisor.processes import Event, Process, Respawn, stop_all, StopTimeouts
from rmlgs_ros.supervisor.settings import (find_executable, instruments, node_arguments,
                                           ros_settings, run_parameters, SetupError, share_file,
                                           watch_hint)
from rmlgs_ros.supervisor.watch import progress_bar
import yaml

DRAIN_WAIT = 10.0  # seconds to wait at most, after the last step, for the last messages
GRAPH_WAIT = 3.0  # seconds the graph is watched for another run before this one starts
USER_STOP = StopTimeouts(sigint=1.5, sigterm=0.5, sigkill=0.5)  # Ctrl-C: all gone within 3 s
JOURNALLED = ('world', 'trainer')  # the nodes that go on from a journal of every step
# Seconds the supervisor's own middleware has to shut down once the report is written: Fast DDS
# can deadlock there (a timer against a peer's leaving, eProsima/Fast-DDS#6502). Then exit 1.
TEARDOWN_GRACE = 30.0


class Interrupted(Exception):
    """SIGINT or SIGTERM came: a user's stop (exit 0, the report marked interrupted)."""


class Run:
    """One experiment: its settings, its resources (on an ExitStack) and how it ended."""

    def __init__(self, args, log=print, stop: StopRequest = None, conclude=lambda run: None):
        self.args, self.log, self.stop, self.conclude = args, log, stop or StopRequest(), conclude
        self.mode = 'in-process' if args.in_process else 'processes'
        self.run_nodes = args.options.nodes
        self.own_graph = args.isolated and args.namespace is None  # no other run can be there
        self.domain = self.env = self.namespace = None  # ros_settings
        self.lock_fds = ()  # the domain lock, inherited by each node's process
        self.folder = self.report = self.params_file = self.udp_profile = None
        self.executor = self.monitor = self.grant = self.recorder = None
        self.processes, self.stopped, self.failure, self.status = {}, {}, None, 1
        self.interrupted = False
        self.started = self.ended = self.summary = self.summary_error = self.concluded = None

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
            self.interrupted, self.status = True, 0
        except (SetupError, ConfigError) as e:  # ConfigError: an in-process node's parameter
            self.failure, self.status = str(e), 2
        except ReportWriteError as e:
            self.failure, self.status = f'the run stopped: {e}', 1
        finally:
            self.ended = time.monotonic()
        return self.status

    def _prepare(self, stack: contextlib.ExitStack) -> None:
        """Take the run's domain and namespace, open its report, start the supervisor's nodes."""
        args = self.args
        try:
            params_file = args.params_file or share_file('config', 'rmlgs.yaml')
            self.udp_profile = share_file('config', 'udp_localhost.xml')  # restarts (isolation)
        except FileNotFoundError as e:
            raise SetupError(str(e)) from None
        self.domain, self.env, self.namespace, self.lock_fds = ros_settings(args, stack)
        hint = watch_hint(self.domain, self.env, self.namespace)  # what differs from this shell
        os.environ.update({k: v for k, v in self.env.items() if k.startswith('ROS_')})
        self.folder = os.path.join(args.report_dir, run_name(args.env_type, args.seed))
        try:
            self.folder = new_folder(self.folder)  # never another run's
            self.report = RunReport(self.folder, {
                'env_type': args.env_type, 'steps': args.steps, 'seed': args.seed,
                'mode': self.mode, 'domain_id': self.domain, 'namespace': self.namespace,
                'isolated': args.isolated, 'params_file': params_file,
                **instruments(args)})
        except OSError as e:
            raise SetupError(f'cannot write the report folder {self.folder}: '
                             f'{e.strerror or e}') from None
        stack.callback(self._end)  # after the nodes stopped (the stack is LIFO)
        try:
            self.params_file, world_params = run_parameters(args, params_file, self.report)
        except (OSError, ValueError, yaml.YAMLError) as e:
            raise SetupError(str(e)) from None
        self._start_readers(stack, world_params)
        ns = f', namespace {self.namespace}' if self.namespace != '/' else ''
        self.log(f'domain {self.domain}{ns}, {self.mode}, report {self.folder}')
        self.log(f'watch it from another terminal: {hint}')

    def _start_readers(self, stack: contextlib.ExitStack, world_params: dict) -> None:
        """Start the supervisor's nodes: the monitor (and its live view), the bag's recorder."""
        args, context = self.args, rclpy.Context()
        context.init(domain_id=self.domain)
        stack.callback(context.try_shutdown)
        self.executor = make_executor(context)  # the monitor hears every step's messages
        stack.callback(self.executor.shutdown)
        self.monitor = Monitor(self.report, args.options, context=context,
                               namespace=self.namespace)
        self._add(stack, self.monitor)
        if args.live:
            from rmlgs_ros.report.live import LiveView
            defaults = WorldConfig()
            self.monitor.live = LiveView(world_params.get('world.width', defaults.width),
                                         world_params.get('world.height', defaults.height),
                                         every=args.live)
        self._refuse(GRAPH_WAIT)  # before it publishes anything where another run may be
        self.grant = Grant(self.monitor)
        self.grant.update(0)
        if args.record:
            from rmlgs_ros.supervisor.recorder import Recorder
            try:
                self.recorder = Recorder(self.report.path('bag'), nodes=self.run_nodes,
                                         context=context, namespace=self.namespace)
            except (ImportError, OSError) as e:
                raise SetupError(f'--record: {e}') from None
            stack.callback(self.recorder.close)
            self._add(stack, self.recorder)

    def _refuse(self, wait: float, started: bool = False) -> None:
        """Refuse to start where an RMLGS run is on the graph already (same domain, namespace)."""
        if self.own_graph:
            return  # a domain held by a lock and a namespace of its own pid
        ours = (*self.args.nodes, 'supervisor')  # once started, each is there once
        taken = names_taken(self.monitor, ours, wait=wait, until=self._check_stop,
                            ours=ours if started else ())
        if taken:
            raise SetupError(
                f'an RMLGS run is already on the graph in ROS domain {self.domain}, namespace '
                f'{self.namespace} ({", ".join(taken)}): use --isolated, or --namespace NS')

    def _start_nodes(self, stack: contextlib.ExitStack) -> None:
        args = self.args
        stack.callback(self._end)  # once the nodes stopped, before the middleware's teardown
        stack.callback(self._stop_processes)
        if args.in_process:
            from rmlgs_ros.nodes.factory import make_node
            for name in args.nodes:
                self._add(stack, make_node(
                    name, context=self.executor.context, use_global_arguments=False,
                    cli_args=node_arguments(name, self.params_file, self.namespace)), close=True)
            return
        respawn = Respawn(respawn=True, max_retries=args.max_restarts,
                          fatal=(EXIT_CONFIG, EXIT_IO),
                          env=transports_after_crash(self.env, self.udp_profile))
        for name in args.nodes:
            self.processes[name] = Process(
                name, self.command(name), env=self.env,
                log_path=self.report.path('logs', f'{name}.log'), respawn=respawn,
                pass_fds=self.lock_fds)
            self.processes[name].start()

    def command(self, name: str) -> list:
        """Return the command line of node ``name``."""
        return [find_executable(name),
                *node_arguments(name, self.params_file, self.namespace)]

    def _check_stop(self) -> None:
        if self.stop.requested:
            raise Interrupted()

    def _spin(self) -> None:
        """Spin until the monitor takes a message (or SPIN_TIMEOUT), then renew the grant."""
        self._check_stop()
        spin_for(self.executor, until=self.monitor.news())
        self.grant.update(self.monitor.steps)

    def _gone(self) -> list:
        """Return the nodes of the run that are not in the graph."""
        present = names_in_namespace(self.monitor)
        return [n for n in self.run_nodes if n not in present]

    def _wait_for_nodes(self) -> Optional[str]:
        """Spin until every node is in the graph (one that crashed restarted); None, or why not."""
        began, procs = time.monotonic(), self.processes.values()
        while time.monotonic() < began + self.args.discovery_timeout:
            self._spin()
            if time.monotonic() - began < NEWCOMER_AGE and not any(p.retries for p in procs):
                # A name twice now is another run's (discovery under load is slow), unless a
                # crashed node's lingers: of two runs, the newcomer refuses (as a node by hand).
                self._refuse(wait=0, started=True)
            missing = self._gone()
            if not missing or self.monitor.steps:
                # A record came: the step loop runs, whatever the graph shows so far (a node's
                # name can take seconds longer to be seen than its topics, on Kilted).
                return None
            failure = self._watch(time.monotonic())
            if failure:
                return failure
        return (f'node(s) never appeared within {self.args.discovery_timeout:.0f} s: '
                f'{", ".join(missing)}')

    def _watch(self, now: float) -> Optional[str]:
        """Handle each node's exit or restart (``ON_EVENT``); return why the run fails, if so."""
        for name, process in self.processes.items():
            event = process.update(now)
            failure = event and ON_EVENT[event.what](self, name, process, event)
            if failure:
                return failure
        return None

    def _follow(self) -> Optional[str]:
        """Follow the steps with a progress bar, handling each event; return None or why not."""
        args, monitor = self.args, self.monitor
        bar = progress_bar(args.steps, args.progress, file=sys.stdout, disable=not args.progress)
        with bar:
            monitor.last_record_at = time.monotonic()
            failure = self._steps(bar)
        return failure or self._on_finished()

    def _steps(self, bar) -> Optional[str]:
        """Spin until every step is recorded; return None or why not."""
        args, monitor = self.args, self.monitor
        while monitor.steps < args.steps:
            self._spin()
            now = time.monotonic()
            failure = self._watch(now) or self._on_stall(now)
            if failure:
                return failure
            bar.update(monitor.steps - bar.n)
        return None

    def _on_stall(self, now: float) -> Optional[str]:
        """Fail the run when no step came for the stall timeout, naming the nodes gone."""
        if now - self.monitor.last_record_at <= self.args.stall_timeout:
            return None
        missing = self._gone()
        stuck = [n for n in missing if n in self.processes  # alive, off the graph: stopped
                 and self.processes[n].popen is not None and self.processes[n].returncode is None]
        gone = [n for n in missing if n not in stuck]
        return (f'no step for {self.args.stall_timeout:.0f} s at step {self.monitor.steps}'
                + (f'; not responding: {", ".join(stuck)}' if stuck else '')
                + (f'; gone: {", ".join(gone)}' if gone else ''))

    def _on_finished(self) -> None:
        """Every step is recorded: spin a little for the last messages, the bag's too."""
        deadline = time.monotonic() + DRAIN_WAIT  # the trainer's last line, the last episodes
        while time.monotonic() < deadline and not self._drained():
            self._spin()
        if not self._drained():
            self.log(f'warning: the last episodes, figures or bag messages did not arrive '
                     f'within {DRAIN_WAIT:.0f} s')

    def _drained(self) -> bool:
        # The last population samples, unless an LCS was restarted (its cycles differ then).
        restarted = any(p.retries for p in self.processes.values())
        return self.monitor.drained(self.args.steps, populations=not restarted) and (
            self.recorder is None or self.recorder.holds(self.args.steps))

    def _add(self, stack: contextlib.ExitStack, node, close: bool = False) -> None:
        """Spin ``node`` on the run's executor until the stack closes."""
        stack.callback(self._destroy, node, close)
        self.executor.add_node(node)

    def _destroy(self, node, close: bool) -> None:
        if close:
            node.close()
        self.executor.remove_node(node)
        node.destroy_node()

    def _stop_processes(self) -> None:
        self.stopped = stop_all(self.processes.values(),
                                USER_STOP if self.interrupted else StopTimeouts())

    def _end(self) -> None:
        """Write the summary and conclude (once); from then on the process ends in time."""
        if not self.concluded:
            self.concluded = True
            self._finish_report()
            self.conclude(self)
            faulthandler.dump_traceback_later(TEARDOWN_GRACE, exit=True)

    def _finish_report(self) -> None:
        """Write the summary (the nodes are stopped); say so if the disk refuses it."""
        if self.status == 2:  # refused before it began: nothing is left behind
            shutil.rmtree(self.folder, ignore_errors=True)
            return
        started = self.started or self.ended or time.monotonic()
        self.summary = summary_of(self, max((self.ended or time.monotonic()) - started, 0.0))
        try:
            self.report.finish(self.summary)
        except ReportWriteError as e:
            self.summary_error = str(e)


def summary_of(run: Run, elapsed: float) -> dict:
    """Return the summary of a run that took ``elapsed`` seconds (``summary.json``)."""
    args, monitor = run.args, run.monitor
    steps = monitor.steps if monitor else 0
    summary = {
        'env_type': args.env_type, 'steps': args.steps, 'steps_done': steps,
        'seed': args.seed, 'mode': run.mode, **instruments(args),
        'domain_id': run.domain, 'namespace': run.namespace,
        'report': run.folder, 'elapsed_s': elapsed,
        'steps_per_second': steps / max(elapsed, 1e-9),
        'first_perfect_block': monitor.first_perfect if monitor else {},
        'failure': run.failure, 'interrupted': run.interrupted, 'stopped_with': run.stopped,
        'restarts': {n: p.retries for n, p in run.processes.items() if p.retries},
        'trainer_performance': monitor.trainer_performance if monitor else None,
        'refused_messages': monitor.refused if monitor else 0,
        'refused_records': monitor.refused_records if monitor else 0,
        'disagreements': monitor.disagreements if monitor else 0,
        **(monitor.program if monitor else ReinforcementProgram()).summary()}
    if run.recorder is not None:
        summary['bag'] = run.recorder.path
    return summary


def on_exited(run: Run, name: str, process: Process, event: Event) -> Optional[str]:
    """Handle a node's exit: it is restarted after a delay, or (fatal, too often) the run fails."""
    if event.what == 'died':
        run.report.event(run.monitor.steps, name, 'died', f'exit {event.code}')
        run.log(f'{name} died (exit {event.code}) at step {run.monitor.steps}: restart '
                f'{process.streak + 1} of {run.args.max_restarts} in {event.delay:.1f} s')
        if name in JOURNALLED:  # it resumes from its journal: refused if behind the records
            process.argv = [*run.command(name), '-p',
                            f'checkpoint.run_step:={run.monitor.steps}']
        return None
    if event.code in (EXIT_CONFIG, EXIT_IO):
        return f'{name} exited {event.code}: {process.last_line()}'
    return (f'{name} died {process.streak + 1} times in a row (last exit {event.code}): '
            'not restarted again')


def on_restarted(run: Run, name: str, process: Process, event: Event) -> None:
    """Handle a node's restart: its steps are awaited anew."""
    run.report.event(run.monitor.steps, name, 'restarted')
    run.monitor.last_record_at = time.monotonic()


# What the run does when a node's process died, gave up or was respawned (processes.Event).
ON_EVENT = {'died': on_exited, 'gave up': on_exited, 'respawned': on_restarted}


def run_experiment(args, log=print, conclude=lambda run: None) -> int:
    """Run one experiment, then ``conclude(run)``; return the exit status (0 after Ctrl-C)."""
    with StopRequest() as stop:
        run = Run(args, log, stop, conclude)
        try:
            with contextlib.ExitStack() as stack:
                run.execute(stack)
        finally:
            faulthandler.cancel_dump_traceback_later()
        if not run.concluded:  # it never had a report (refused as it began)
            conclude(run)
    return run.status
