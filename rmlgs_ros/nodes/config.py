"""
Every node's parameters, declared once: dataclass fields that carry their descriptions.

A field is ``dataclasses.field(default=..., metadata={'doc': '...'})``; ``'read_only': True``
fixes it at start; ``'range': Range(lo, hi)`` bounds a number (``core.errors.Range``; a number
without one is bounded only by its type: int64, or the largest float). A node's parameters are
groups ``(prefix, dataclass instance)``: the engine's ``Params`` (``lcs.*``), ``WorldConfig``
(``world.*``), ``TrainerConfig`` (``trainer.*``) and the node-level dataclasses below. Each
dataclass checks its values when it is built (a bad one is a ``ParameterError`` naming its
field), so building all of a node's groups validates a whole batch of parameters before any of
it is applied.

Plain Python (no rclpy): the nodes declare their parameters from here, ``test/test_config.py``
checks ``config/rmlgs.yaml`` against it, and ``python -m rmlgs_ros.nodes.config`` prints the
parameter table of ``docs/parameters.md`` (``test/test_params.py`` checks that it shows it).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Dict, Iterable, List, NamedTuple, Optional, Tuple

from rmlgs_ros.core.classifier import MAX_BITS, Params
from rmlgs_ros.core.errors import check_ranges, ParameterError, Range
from rmlgs_ros.core.files import check_writable
from rmlgs_ros.core.reinforcement import TrainerConfig
from rmlgs_ros.core.roles import FLAT, FLAT_SPECS, Options, SPECS
from rmlgs_ros.core.world import Hearing, WorldConfig

ROLES = (*SPECS, *FLAT_SPECS)  # the hierarchy's LCS, and the flat architecture's one
MAX_CELLS = max(spec.cells for spec in SPECS.values())


def param(default, doc: str, read_only: bool = False, within: Optional[Range] = None):
    """Return a dataclass field for a parameter: its default, description, mutability, range."""
    return dataclasses.field(default=default, metadata={'doc': doc, 'read_only': read_only,
                                                        'range': within})


def _is_int(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_float(value) -> bool:
    return isinstance(value, float) and math.isfinite(value)


class _Checked:
    """A node-level group: checks each field's type and range, then the rules in ``_rules()``."""

    def __post_init__(self):
        """Check every value; raise ``ParameterError`` naming the first bad one."""
        for f in dataclasses.fields(self):
            value, default = getattr(self, f.name), f.default
            if isinstance(default, (list, tuple)):
                ok = isinstance(value, (list, tuple)) and all(isinstance(v, str) for v in value)
                object.__setattr__(self, f.name, tuple(value) if ok else value)
            elif isinstance(default, float):
                ok = _is_float(value) or _is_int(value)
            elif isinstance(default, bool):
                ok = isinstance(value, bool)
            elif isinstance(default, int):
                ok = _is_int(value)
            else:
                ok = isinstance(value, str)
            if not ok:
                expected = {list: 'a list of strings', tuple: 'a list of strings',
                            float: 'a finite number'}.get(type(default), type(default).__name__)
                raise ParameterError(f.name, f'value {value!r} is invalid (expected {expected})')
        check_ranges(self)
        for field, ok, need in self._rules():
            if not ok:
                raise ParameterError(field, f'value {getattr(self, field)!r} is invalid ({need})')

    def _rules(self):
        return ()


@dataclasses.dataclass(frozen=True)
class LcsParams(_Checked):
    """The LCS node's own parameters (the engine's are ``Params``, as ``lcs.*``)."""

    condition_bits: int = param(SPECS['lcs_1'].condition_bits, 'message length', True,
                                Range(1, MAX_BITS))
    action_bits: int = param(SPECS['lcs_1'].action_bits, 'action length', True,
                             Range(1, MAX_BITS))
    cells: int = param(SPECS['lcs_1'].cells,
                       'cells moved per step (0: route the message instead, as LCS-C; the flat '
                       'LCS: 0, its speed bit says)', True, Range(0, MAX_CELLS))
    seed: int = param(0, "the run's seed (each node derives its own stream from it and its "
                      'name)', True, Range(0))
    rules_file: str = param('', 'rule store to start from (the engine save format; empty: '
                            'random rules)')
    max_abs_reward: float = param(1000.0, 'rewards larger in magnitude than this are refused',
                                  within=Range(0, open_lo=True))

    @classmethod
    def for_role(cls, role: str) -> 'LcsParams':
        """Return the defaults of one LCS (lcs_c, lcs_1, lcs_2, or flat)."""
        spec = {**SPECS, **FLAT_SPECS}[role]
        return cls(spec.condition_bits, spec.action_bits, spec.cells)

    def _rules(self):
        return (
            ('condition_bits', self.cells or self.condition_bits >= 2,
             'at least 2 to route (cells 0)'),
            ('action_bits', not self.cells or self.action_bits == 4,
             '4 (north, east, south, west) to move'),
        )


@dataclasses.dataclass(frozen=True)
class LcsCheckpoint(_Checked):
    """Where and how often an LCS node saves its rule store (``checkpoint.*``)."""

    path: str = param('', 'file the rule store is saved to (empty: not saved)')
    period: int = param(0, 'cycles between checkpoints, as .npz arrays (at shutdown: JSON; 0: '
                        'only then)', within=Range(0))
    resume: bool = param(False, 'start from the checkpoint if there is one (after a crash)', True)

    def _rules(self):
        problem = _path_problem(self.path)
        return (('path', not problem, problem),)


@dataclasses.dataclass(frozen=True)
class JournalCheckpoint(_Checked):
    """The journal the world or the trainer writes after every step (``checkpoint.*``)."""

    path: str = param('', 'journal the node is saved to after each step (empty: none)', True)
    resume: bool = param(False, 'start from the checkpoint if there is one (after a crash)', True)
    run_step: int = param(-1, "the run's records when it was restarted (-1: not known): a journal "
                          'that resumes behind them is refused', True, Range(-1))

    _rules = LcsCheckpoint._rules  # the path is checked as the rule store's


@dataclasses.dataclass(frozen=True)
class WorldParams(_Checked):
    """The world node's own parameters (the world's are ``WorldConfig``, as ``world.*``)."""

    seed: int = param(0, "the run's seed (the world's random stream is derived from it)", True,
                      Range(0))
    steps: int = param(0, 'steps to run (0: no limit)', True, Range(0))
    resend_timeout: float = param(
        0.5, 'seconds without an answer before the pending step is re-sent', True,
        Range(0, open_lo=True))
    recorders: int = param(
        0, 'subscribers of step_record to wait for before step 0 (the supervisor: 1)', True,
        Range(0))


@dataclasses.dataclass(frozen=True)
class TrainerParams(_Checked):
    """The trainer node's own parameters (the program's are ``TrainerConfig``, ``trainer.*``)."""

    performance_period: int = param(
        10, 'steps between performance messages (and after the last step of a run)',
        within=Range(1))


def _path_problem(path: str) -> str:
    """Return why a checkpoint cannot be written at ``path`` ('' if it can, or if empty)."""
    if not path:
        return ''
    try:
        check_writable(path)
    except ValueError as e:
        return str(e)
    return ''


CHECKS_OBSERVATIONS = ('trainer', 'lcs_c', FLAT)  # by world.emergency_distance (the world's)


def groups(node: str) -> List[Tuple[str, object]]:
    """
    Return the parameter groups ``(prefix, defaults)`` of a node: world, trainer or an LCS.

    Every node has the run's ``experiment.*`` options (``roles.Options``).
    """
    if node == 'world':
        return [('world', WorldConfig()), ('', WorldParams()), ('checkpoint', JournalCheckpoint()),
                ('experiment', Options())]
    # The nodes that check an observation against a world state know when the emergency is heard.
    hearing = [('world', Hearing())] if node in CHECKS_OBSERVATIONS else []
    if node == 'trainer':
        return [('trainer', TrainerConfig()), ('', TrainerParams()),
                ('checkpoint', JournalCheckpoint()), ('experiment', Options()), *hearing]
    return [('lcs', Params()), ('', LcsParams.for_role(node)), ('checkpoint', LcsCheckpoint()),
            ('experiment', Options()), *hearing]


class Declared(NamedTuple):
    """One declared parameter, as ROS sees it."""

    name: str
    default: object
    doc: str
    read_only: bool
    bounds: Optional[Range]  # None: not a number


def to_ros(value):
    """Return a field's value as a ROS parameter value (tuples of cells as flat lists)."""
    if isinstance(value, tuple):
        flat = []
        for v in value:
            flat.extend(v if isinstance(v, tuple) else [v])
        return flat
    return value


def from_ros(cls, field: str, value):
    """Return a ROS parameter value as the field's value (flat cell lists as pairs)."""
    if cls is WorldConfig and field == 'robot_starts':
        if not isinstance(value, (list, tuple)) or len(value) % 2:
            raise ParameterError('robot_starts', f'value {list(value)!r} is invalid (x, y pairs: '
                                 'an even number of values)')
        return tuple(zip(value[::2], value[1::2]))
    return value


def name_of(prefix: str, field: str) -> str:
    """Return the ROS name of a field of the group ``prefix``."""
    return f'{prefix}.{field}' if prefix else field


def declared(node: str) -> List[Declared]:
    """Return every parameter a node declares, with its default, description and mutability."""
    out = []
    for prefix, defaults in groups(node):
        for f in dataclasses.fields(defaults):
            default = to_ros(getattr(defaults, f.name))
            number = _is_int(default) or isinstance(default, float)
            out.append(Declared(name_of(prefix, f.name), default, f.metadata.get('doc', ''),
                                f.metadata.get('read_only', False),
                                (f.metadata.get('range') or Range()) if number else None))
    return out


def build(node_groups: Iterable[Tuple[str, object]], values: dict) -> Dict[str, object]:
    """
    Build every group of a node from ROS values ``{name: value}`` (all of them, or the changes).

    Raises ``ParameterError`` naming the first invalid parameter; nothing is built partly.
    """
    built = {}
    for prefix, current in node_groups:
        cls = type(current)
        try:
            kwargs = {f.name: from_ros(cls, f.name, values[name_of(prefix, f.name)])
                      for f in dataclasses.fields(current) if name_of(prefix, f.name) in values}
            if cls is Params:
                built[prefix] = Params.from_dict({**current.to_dict(), **kwargs})
            else:
                built[prefix] = dataclasses.replace(current, **kwargs)
        except TypeError as e:  # a value of the wrong shape (e.g. a number for a cell)
            raise ValueError(f'parameters {name_of(prefix, "*")}: {e}') from None
        except ParameterError as e:  # a group names its field alone: name the parameter
            raise ParameterError(name_of(prefix, e.name), e.problem) from None
    return built


def _cell(value) -> str:
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple)):
        return '[' + ', '.join(repr(v) if isinstance(v, str) else str(v) for v in value) + ']'
    return str(value)


def ros_type(value) -> str:
    """Return the ROS 2 parameter type of a value (as ``ros2 param describe`` names it)."""
    if isinstance(value, (list, tuple)):
        return ros_type(value[0] if value else '') + '_array'
    return {bool: 'bool', int: 'integer', float: 'double'}.get(type(value), 'string')


def usage(node: str) -> str:
    """Return a node executable's ``--help``: how to start it, then its parameters one a line."""
    lines = [f'usage: {node} [-h] [--ros-args -p NAME:=VALUE ... --params-file FILE]', '',
             f'Start the {node} node of an RMLGS run (the supervisor starts them all).', '',
             'parameters:']
    for d in declared(node) if node in ('world', 'trainer', *ROLES) else ():
        bounds = f', range {d.bounds}' if d.bounds else ''
        fixed = ', read-only' if d.read_only else ''
        default = _cell(d.default) or "''"
        lines.append(f'  {d.name} ({ros_type(d.default)}, default {default}{bounds}'
                     f'{fixed}): {d.doc}')
    return '\n'.join(lines)


def table() -> str:
    """Return the parameter table in markdown: a row per parameter and node kind."""
    rows = ['| node | parameter | default | range | meaning |', '|---|---|---|---|---|']
    for label, nodes in (('world', ('world',)), ('trainer', ('trainer',)),
                         (', '.join(ROLES), ROLES)):
        per_node = {n: {d.name: d for d in declared(n)} for n in nodes}
        for name in sorted(set().union(*per_node.values())):
            have = [n for n in nodes if name in per_node[n]]  # some roles only: named
            d = per_node[have[0]][name]
            defaults = [_cell(per_node[n][name].default) for n in have]
            default = defaults[0] if len(set(defaults)) == 1 else ' / '.join(defaults)
            doc = d.doc + (' (read-only)' if d.read_only else '')
            bounds = f'`{d.bounds}`' if d.bounds else ''
            who = label if len(have) == len(nodes) else ', '.join(have)
            rows.append(f'| {who} | `{name}` | `{default}` | {bounds} | {doc} |')
    return '\n'.join(rows) + '\n'


if __name__ == '__main__':
    print(table(), end='')
