"""
The supervisor's command line: one whole RMLGS experiment (``supervisor.run``), no launch files.

The run's instruments are the options named after the fields of ``Options`` (every node reads
them as its ``experiment.*`` parameters).
"""

import argparse
import os
import sys

from rclpy.utilities import remove_ros_args
from rmlgs_ros.core.errors import ParameterError
from rmlgs_ros.core.roles import ARCHITECTURES, CREDITS, Options, SCHEDULES
from rmlgs_ros.core.world import ENV_TYPES
from rmlgs_ros.supervisor.run import run_experiment
from rmlgs_ros.supervisor.settings import INSTRUMENTS

CHOICES = {'architecture': ARCHITECTURES, 'schedule': SCHEDULES, 'credit': CREDITS}


def make_parser() -> argparse.ArgumentParser:
    """Return the parser of the command line; the run's instruments come from ``Options``."""
    parser = argparse.ArgumentParser(
        prog='supervisor', description='Run an RMLGS experiment: world, LCS-C, LCS-1, LCS-2 and '
        'trainer, each its own process (or all in this one), in the ROS domain of the '
        'environment (or, with --isolated, in one of its own).')
    add = parser.add_argument
    add('--env-type', type=int, default=1, choices=sorted(ENV_TYPES),
        help='1: one robot, fixed start; 2: one robot, random start; 3: three robots, fixed '
        'starts; 4: three robots, random (default 1)')
    add('--steps', type=int, default=2000, help='steps to run (default 2000)')
    add('--seed', type=int, default=0, help="the run's seed (default 0)")
    add('--in-process', action='store_true',
        help='run every node in this process, on one executor')
    add('--params-file', help='parameter file (default: the installed config/rmlgs.yaml)')
    add('--report-dir', default='runs', help='where the report folder goes (default ./runs)')
    add('--record', action='store_true',
        help="record the run's topics as a rosbag2 bag (MCAP) in the report")
    add('--isolated', action='store_true',
        help='a free ROS domain of its own (1-101, held by a lock file), localhost discovery and '
        'a namespace of its own: for tests, benchmarks and runs side by side')
    add('--domain-id', type=int,
        help='ROS domain ID (default: ROS_DOMAIN_ID, else 0; with --isolated the lowest free)')
    add('--discovery', choices=('localhost', 'subnet'),
        help="DDS discovery range (default: the environment's; with --isolated localhost)")
    add('--nodes', help='the nodes this supervisor starts; the others are expected from '
        'elsewhere, e.g. another host (default: all of the run, five; with --architecture flat '
        'world,trainer,flat)')
    for f in INSTRUMENTS:
        add('--' + f.name.replace('_', '-'), type=type(f.default), default=f.default,
            choices=CHOICES.get(f.name), help=f'{f.metadata["doc"]} (default {f.default})')
    add('--namespace', help="the run's ROS namespace (default /; with --isolated "
        '/rmlgs_<pid>_<domain>); nodes started elsewhere must use it too')
    add('--discovery-timeout', type=float, default=30.0,
        help='seconds to wait for every node to appear (default 30)')
    add('--stall-timeout', type=float, default=30.0,
        help='seconds without a new step before the run fails (default 30)')
    add('--max-restarts', type=int, default=5,
        help='restarts of one node before the run fails (default 5)')
    add('--checkpoint-period', type=int, default=50,
        help='LCS cycles between rule-store checkpoints (default 50)')
    add('--no-figures', action='store_true',
        help="don't draw the figures of the report at the end")
    add('--live', type=int, nargs='?', const=1, metavar='EVERY',
        help='show the world in the terminal, every EVERY steps (default 1)')
    add('--progress', type=float, default=1.0,
        help='seconds between progress lines (0: none; default 1)')
    return parser


def parse_args(argv):
    """Parse the command line (ROS arguments removed)."""
    parser = make_parser()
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
        args.options = Options(**{f.name: getattr(args, f.name) for f in INSTRUMENTS})
    except ParameterError as e:
        parser.error(f'--{e.name.replace("_", "-")}: {e.problem}')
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


def conclude(run) -> None:
    """Print why the run failed (if it did), the summary and draw the figures."""
    if run.failure:
        print(f'error: {run.failure}', file=sys.stderr)
    if run.summary is None:
        return  # it never began: nothing to sum up
    if run.summary_error:
        print(f'error: summary.json not written: {run.summary_error}', file=sys.stderr)
    print_summary(run.summary)
    if not run.args.no_figures and run.summary['steps_done'] and not run.summary_error:
        draw_figures(run.folder)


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


def main(argv=None):
    """Run the supervisor (``ros2 run rmlgs_ros supervisor --help``)."""
    args = parse_args(remove_ros_args(sys.argv if argv is None else argv)[1:])
    return run_experiment(args, log=lambda line: print(line, flush=True), conclude=conclude)
