"""A run's settings: its instruments, its parameter file, each node's ROS arguments, its domain."""

import contextlib
import dataclasses
import difflib
import os
import shutil
import sys

from rmlgs_ros.contract import PERFORMANCE
from rmlgs_ros.core.roles import Options
from rmlgs_ros.nodes.config import CHECKS_OBSERVATIONS, declared, ROLES
from rmlgs_ros.report.writer import RunReport
from rmlgs_ros.supervisor.isolation import DomainLock, isolated_env
import yaml

PACKAGE = 'rmlgs_ros'
DISCOVERY_ENV = ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY')
# The options a run chooses: Options' fields but the population samples' period (the default).
INSTRUMENTS = tuple(f for f in dataclasses.fields(Options) if f.name != 'population_period')
SHARED = '/**'  # the section of every node
ROS_WIDE = ('use_sim_time',)  # a parameter every ROS 2 node has


class SetupError(Exception):
    """The run cannot start (bad settings, no domain, an unwritable report folder): exit 2."""


def _ament(getter: str, *parts) -> list:
    """Return [the package's folder by ``ament_index_python.packages.<getter>``, + parts] or []."""
    with contextlib.suppress(ImportError, LookupError, ValueError, OSError):
        from ament_index_python import packages
        return [os.path.join(getattr(packages, getter)(PACKAGE), *parts)]
    return []


def share_file(*parts) -> str:
    """Return a file of the package's share folder (installed, or in the source checkout)."""
    candidates = [*_ament('get_package_share_directory', *parts),
                  os.path.join(sys.prefix, 'share', PACKAGE, *parts),
                  os.path.join(os.path.dirname(__file__), '..', '..', *parts)]
    for path in candidates:
        if os.path.exists(path):
            return os.path.abspath(path)
    raise FileNotFoundError(f'{os.path.join(*parts)} not found in {candidates}')


def find_executable(name: str) -> str:
    """Return the executable ``name``: lib/<package>/ (ROS), else a sibling, else on the PATH."""
    candidates = [*_ament('get_package_prefix', 'lib', PACKAGE, name),
                  os.path.join(os.path.dirname(os.path.abspath(sys.argv[0])), name),
                  os.path.join(os.path.dirname(sys.executable), name)]
    found = next((path for path in candidates if os.path.isfile(path)
                  and os.access(path, os.X_OK)), None) or shutil.which(name)
    if not found:
        raise FileNotFoundError(f'executable {name} not found in {candidates}')
    return found


def instruments(args) -> dict:
    """Return the run's preset and instruments as config.json and summary.json name them."""
    options = args.options
    values = {'preset': args.preset, **{f.name: getattr(options, f.name) for f in INSTRUMENTS}}
    if options.schedule != 'modular':
        values['pretrain_steps'] = 0  # no pretraining
    return values


def load_params(path: str) -> dict:
    """Return a ROS 2 parameter file's sections; ``SetupError`` if it is missing or malformed."""
    try:
        with open(path) as f:
            params = yaml.safe_load(f)
    except (OSError, yaml.YAMLError) as e:
        raise SetupError(f'--params-file {path}: {getattr(e, "strerror", None) or e}'
                         .replace('\n', ' ')) from None
    if not isinstance(params, dict) or not all(
            isinstance(v, dict) and isinstance(v.get('ros__parameters', {}), dict)
            for v in params.values()):
        raise SetupError(f'--params-file {path}: not a ROS 2 parameter file '
                         '(<node>: {ros__parameters: {name: value}})')
    return params


def section(params: dict, node: str) -> dict:
    """Return a node's ``ros__parameters`` in ``params`` (``/**``: every node's), made if new."""
    key = SHARED if node == SHARED else f'/**/{node}'
    return params.setdefault(key, {}).setdefault('ros__parameters', {})


def merge(params: dict, other: dict) -> dict:
    """Merge the sections of ``other`` into ``params`` (its values win); return ``params``."""
    for key, body in other.items():
        params.setdefault(key, {}).setdefault('ros__parameters', {}).update(
            body.get('ros__parameters', {}))
    return params


def value_of(params: dict, node: str, name: str, default=None):
    """Return the value ``params`` gives a node's parameter: its own section's, else ``/**``'s."""
    for key in (f'/**/{node}', node, f'/{node}', SHARED):
        values = params.get(key, {}).get('ros__parameters', {})
        if name in values:
            return values[name]
    return default


def check_names(params: dict) -> None:
    """Refuse (``SetupError``) an entry that names no parameter of its node, naming close ones."""
    names = {node: [d.name for d in declared(node)] + list(ROS_WIDE)
             for node in ('world', 'trainer', *ROLES)}
    names[SHARED] = sorted({n for node in names.values() for n in node})
    for key, body in params.items():
        node = key if key == SHARED else key.rsplit('/', 1)[-1]
        if node not in names:
            raise SetupError(f'{key}: no such node of a run; the nodes are '
                             f'{", ".join(n for n in names if n != SHARED)}')
        for name in body.get('ros__parameters', {}):
            if name not in names[node]:
                close = difflib.get_close_matches(name, names[node], n=3)
                where = 'no node has' if node == SHARED else f'{node} has'
                raise SetupError(f'{where} no parameter {name}' + (
                    f'; did you mean {", ".join(close)}?' if close else ''))


def run_parameters(args, params_file: str, report: RunReport) -> tuple:
    """
    Write the run's parameter file into the report; return its path and the world's section.

    The given file, then the user's values (``args.user_params``), then this run's settings, each
    node's in its own ``/**/<node>`` section (a ``-p`` would lose to a node section of the file).
    """
    params = merge(load_params(params_file), getattr(args, 'user_params', {}))
    section(params, SHARED)['seed'] = args.seed
    options = {f'experiment.{k}': v for k, v in dataclasses.asdict(args.options).items()}
    # The world starts step 0 once its recorders subscribed: the monitor, and the bag's.
    section(params, 'world').update({'world.env_type': args.env_type, 'steps': args.steps,
                                     'recorders': 1 + bool(args.record)})
    # The nodes that check an observation hear the emergency where the world makes it.
    heard = value_of(params, 'world', 'world.emergency_distance')
    for name in [n for n in args.options.nodes if n in CHECKS_OBSERVATIONS and heard is not None]:
        section(params, name)['world.emergency_distance'] = heard
    # Checkpoints: a node that is restarted goes on from where it was.
    for name in args.options.nodes:
        lcs = name in args.options.lcs_names
        folder = 'rules' if lcs else 'state'
        section(params, name).update({'checkpoint.path': report.path(folder, name + '.json'),
                                      'checkpoint.resume': True, **options})  # the instruments
        if lcs:
            section(params, name)['checkpoint.period'] = args.checkpoint_period
    path = report.path('parameters.yaml')
    with open(path, 'w') as f:
        yaml.safe_dump(params, f, sort_keys=False)
    return path, section(params, 'world')


def node_arguments(name: str, params_file: str, namespace: str) -> list:
    """Return the ROS arguments of one node of the run."""
    return ['--ros-args', '-r', f'__node:={name}', '-r', f'__ns:={namespace}',
            '--params-file', params_file]


def ros_settings(args, stack: contextlib.ExitStack):
    """
    Return the run's (domain, environment of the nodes, namespace, lock fds).

    With ``--isolated``: a free domain held by a lock (released when ``stack`` closes, and by each
    node that inherits its fd when it ends), localhost discovery, ``/rmlgs_<pid>_<domain>``.
    """
    discovery = args.discovery or ('localhost' if args.isolated else None)
    fds = ()
    if args.isolated:
        lock = DomainLock(args.domain_id)
        try:
            domain = lock.acquire()
        except RuntimeError as e:
            raise SetupError(str(e)) from None
        stack.callback(lock.release)
        fds = (lock.fileno(),)
    elif args.domain_id is not None:
        domain = args.domain_id
    else:
        text = os.environ.get('ROS_DOMAIN_ID', '').strip() or '0'
        if not text.isdigit() or int(text) > 232:
            raise SetupError(f'ROS_DOMAIN_ID={text!r} is not a domain ID (0 to 232)')
        domain = int(text)
    env = isolated_env(domain, discovery == 'localhost') if discovery \
        else {**os.environ, 'ROS_DOMAIN_ID': str(domain)}
    namespace = args.namespace or (f'/rmlgs_{os.getpid()}_{domain}' if args.isolated else '/')
    return domain, env, namespace, fds


def watch_hint(domain: int, env: dict, namespace: str) -> str:
    """Return the command that shows the run from another terminal: ros2 if there, else watch."""
    words = [] if domain == 0 else [f'ROS_DOMAIN_ID={domain}']
    words += [f'{k}={env[k]}' for k in DISCOVERY_ENV if k in env and env[k] != os.environ.get(k)]
    if shutil.which('ros2'):
        topic = namespace.rstrip('/') + '/' + PERFORMANCE
        return ' '.join(words + ['ros2', 'topic', 'echo', topic, 'std_msgs/msg/String'])
    own = os.path.join(os.path.dirname(sys.executable), 'watch')
    command = 'watch' if shutil.which('watch') == own else own
    return ' '.join(words + [command] + (['--namespace', namespace] if namespace != '/' else []))
