"""The supervisor's command line: one whole RMLGS experiment (``supervisor.run``)."""

import argparse
import dataclasses
import os
import sys

from rmlgs_ros.core.classifier import PRESETS
from rmlgs_ros.core.errors import ParameterError
from rmlgs_ros.core.roles import CHOICES, Options
from rmlgs_ros.core.world import ENV_TYPES
from rmlgs_ros.supervisor.processes import Respawn
from rmlgs_ros.supervisor.run import run_experiment
from rmlgs_ros.supervisor.settings import (check_names, INSTRUMENTS, load_params, merge,
                                           section, SetupError, SHARED, value_of)
import yaml

# The run's values a flag sets, else the user's parameters: (flag, node, parameter, default).
RUN_VALUES = (('env_type', 'world', 'world.env_type', 1), ('steps', 'world', 'steps', 2000),
              ('seed', 'world', 'seed', 0))


class Parser(argparse.ArgumentParser):
    """An argument parser whose refusal is one line: ``error: ...``, exit 2."""

    def error(self, message):
        """Print the one line and exit 2."""
        self.exit(2, f'error: {message} (see {self.prog} --help)\n')


def make_parser() -> argparse.ArgumentParser:
    """Return the parser of the command line; the run's instruments come from ``Options``."""
    parser = Parser(
        prog='supervisor', description='Run an RMLGS experiment: world, LCS-C, LCS-1, LCS-2 and '
        'trainer, each its own process (or all in this one), in the ROS domain of the '
        'environment (or, with --isolated, in one of its own). A value of the parameter file '
        '(or --set) is used unless its flag is given. After --ros-args: -r __ns:=NS (as '
        '--namespace), -p NAME:=VALUE (as --set), --params-file FILE (merged over the first).')
    add = parser.add_argument
    add('--env-type', type=int, choices=sorted(ENV_TYPES),
        help='1: one robot, fixed start; 2: one robot, random start; 3: three robots, fixed '
        'starts; 4: three robots, random (default: world.env_type of the file, else 1)')
    add('--steps', type=int, help="steps to run (default: the file's, else 2000)")
    add('--seed', type=int, help="the run's seed (default: the file's, else 0)")
    add('--in-process', action='store_true',
        help='run every node in this process, on one executor')
    add('--params-file', help='parameter file (default: the installed config/rmlgs.yaml)')
    add('--preset', default='default', choices=list(PRESETS),
        help="the LCS nodes' engine parameters (lcs.*) a run starts from: "
        f'{", ".join(PRESETS)} (docs/classifier.md); they win over the parameter files, '
        '--set and -p over them (default: default)')
    add('--set', action='append', default=[], metavar='[NODE:]NAME=VALUE',
        help='set a parameter of every node that has it, or of NODE alone (e.g. '
        'world.env_type=3, lcs_1:lcs.c_bid=0.2); repeatable; VALUE is YAML')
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
        add('--' + f.name.replace('_', '-'), type=type(f.default), choices=CHOICES.get(f.name),
            help=f'{f.metadata["doc"]} (default: experiment.{f.name} of the file, else '
            f'{f.default})')
    add('--namespace', help="the run's ROS namespace (default /; with --isolated "
        '/rmlgs_<pid>_<domain>); nodes started elsewhere must use it too')
    add('--discovery-timeout', type=float, default=30.0,
        help='seconds to wait for every node to appear (default 30)')
    add('--stall-timeout', type=float, default=30.0,
        help='seconds without a new step before the run fails (default 30)')
    add('--max-restarts', type=int, default=5,
        help=f'restarts of one node in a row (each up less than {Respawn.stable:.0f} s) before '
        'the run fails (default 5)')
    add('--checkpoint-period', type=int, default=50,
        help='LCS cycles between rule-store checkpoints (default 50)')
    add('--no-figures', action='store_true',
        help="don't draw the figures of the report at the end")
    add('--live', type=int, nargs='?', const=1, metavar='EVERY',
        help='show the world in the terminal, every EVERY steps (default 1)')
    add('--progress', type=float, default=1.0,
        help='seconds between updates of the progress bar (0: none; default 1)')
    return parser


def ros_arguments(argv: list) -> tuple:
    """Return ``(argv without ROS arguments, their namespace, files, -p values as NAME=VALUE)``."""
    rest, namespace, files, values, ros = [], None, [], [], False
    words = iter(argv)
    for word in words:
        if word in ('--ros-args', '--') and (ros or word == '--ros-args'):
            ros = word == '--ros-args'
            continue
        if not ros:
            rest.append(word)
            continue
        value = next(words, '') if word in ('-r', '--remap', '-p', '--param', '--params-file') \
            else None
        if word == '--params-file':
            files.append(value)
        elif word in ('-p', '--param') and ':=' in value:
            values.append(value.replace(':=', '=', 1))
        elif word in ('-r', '--remap') and value.startswith('__ns:='):
            namespace = value[len('__ns:='):]
        else:
            raise SetupError(f'--ros-args {word} {value or ""}'.rstrip() + ': not for a whole '
                             'run (it takes -r __ns:=NS, -p NAME:=VALUE, --params-file FILE)')
    return rest, namespace, files, values


def user_parameters(files: list, sets: list, preset: str = 'default') -> dict:
    """Return the user's parameters: the files merged in order, the preset, ``--set`` (checked)."""
    params = {}
    for path in files:
        merge(params, load_params(path))
    values = {f'lcs.{k}': v for k, v in PRESETS[preset].items()}
    for body in params.values():  # the preset's values win over every section of the files
        body['ros__parameters'].update((k, v) for k, v in values.items()
                                       if k in body['ros__parameters'])
    section(params, SHARED).update(values)
    for item in sets:
        name, equals, text = item.partition('=')
        node, _, name = name.rpartition(':')
        if not equals or not name:
            raise SetupError(f'--set {item}: not [NODE:]NAME=VALUE')
        try:
            section(params, node or SHARED)[name] = yaml.safe_load(text)
        except yaml.YAMLError:
            raise SetupError(f'--set {item}: {text!r} is not a YAML value') from None
    check_names(params)
    return params


def resolve(args, parser) -> None:
    """Set the run's values: a flag given, else the user's parameters, else the default."""
    params = args.user_params
    for flag, node, name, default in RUN_VALUES:
        if getattr(args, flag) is None:  # the world's steps 0 ('no limit') is no run's length
            value = value_of(params, node, name, default)
            setattr(args, flag, default if flag == 'steps' and value == 0 else value)
        if type(getattr(args, flag)) is not int:
            parser.error(f'{name}: {getattr(args, flag)!r} is not an integer')
    if args.env_type not in ENV_TYPES:
        parser.error(f'world.env_type: {args.env_type} is not one of {sorted(ENV_TYPES)}')
    for f in dataclasses.fields(Options):
        if getattr(args, f.name, None) is None:
            setattr(args, f.name, value_of(params, 'world', f'experiment.{f.name}', f.default))
    try:
        args.options = Options(**{f.name: getattr(args, f.name)
                                  for f in dataclasses.fields(Options)})
    except ParameterError as e:
        parser.error(f'--{e.name.replace("_", "-")}: {e.problem}')


def parse_args(argv):
    """Parse the command line (its ROS arguments for the whole run) and the user's parameters."""
    parser = make_parser()
    try:
        argv, namespace, files, values = ros_arguments(argv)
        args = parser.parse_args(argv)
        if namespace is not None and args.namespace not in (None, namespace):
            raise SetupError(f'--namespace {args.namespace} and --ros-args -r __ns:={namespace}')
        args.namespace = args.namespace or namespace
        args.user_params = user_parameters(
            [args.params_file] * bool(args.params_file) + files, args.set + values, args.preset)
        args.params_file = args.params_file or (files[0] if files else None)
    except SetupError as e:
        parser.error(str(e))
    resolve(args, parser)
    if args.steps < 1:
        parser.error('--steps must be at least 1')
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error('--domain-id must be 0 to 232')
    if args.namespace is not None:
        args.namespace = '/' + args.namespace.strip('/')
    if args.live:
        args.progress = 0  # the live view shows the progress; lines would scroll it away
    nodes = args.options.nodes
    args.nodes = [n for n in (args.nodes or ','.join(nodes)).split(',') if n]
    unknown = sorted(set(args.nodes) - set(nodes))
    if unknown:
        parser.error(f'--nodes: unknown node(s) {", ".join(unknown)}; they are {", ".join(nodes)}')
    return args


def print_summary(summary: dict, out=sys.stdout) -> None:
    """Print the final measures as a table."""
    done = (f'interrupted at step {summary["steps_done"]} of {summary["steps"]}'
            if summary.get('interrupted') else f'{summary["steps_done"]}/{summary["steps"]} steps')
    print(f'RMLGS run: env type {summary["env_type"]}, {done}, seed {summary["seed"]}, '
          f'preset {summary.get("preset", "default")}, {summary["mode"]}, '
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
    if run.args.no_figures or not run.summary['steps_done'] or run.summary_error:
        return
    if run.summary['interrupted']:
        print(f'  figures not drawn (the run was stopped): figures {run.folder}')
    else:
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
    args = parse_args((sys.argv if argv is None else argv)[1:])
    return run_experiment(args, log=lambda line: print(line, flush=True), conclude=conclude)
