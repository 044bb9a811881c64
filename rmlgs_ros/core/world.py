"""
The RMLGS world: a grid, a fixed goal, a light that wanders toward it, one or three robots.

Coordinates are ``(x, y)`` cells, ``x`` growing east and ``y`` growing north. Distances are
Chebyshev distances (a move is one of the 8 neighbouring cells). The four environment types of the
paper: 1 one robot, fixed start; 2 one robot, random start; 3 three robots, fixed starts;
4 three robots, random starts. With three robots the one nearest the light (lowest index on a tie)
is the active one and only it moves.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Optional, Tuple

import numpy as np
from rmlgs_ros.core.errors import check_ranges, ParameterError, Range

ENV_TYPES = {1: (1, False), 2: (1, True), 3: (3, False), 4: (3, True)}  # robots, random starts
ENV_NAMES = {1: 'one robot, fixed start', 2: 'one robot, random start',
             3: 'three robots, fixed starts', 4: 'three robots, random starts'}
DIRECTIONS = 'NESW'
_NEIGHBOURS = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1) if dx or dy]

Cell = Tuple[int, int]


def distance(a: Cell, b: Cell) -> int:
    """Return the Chebyshev distance between two cells."""
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def active_robot(robots, light: Cell) -> int:
    """Return the index of the robot nearest the light (the lowest index on a tie)."""
    d = [distance(r, light) for r in robots]
    return d.index(min(d))


def sense(robot: Cell, light: Cell) -> str:
    """Detector: the light's direction from the robot as 4 flags, north, east, south, west."""
    dx, dy = light[0] - robot[0], light[1] - robot[1]
    return ''.join('1' if flag else '0' for flag in (dy > 0, dx > 0, dy < 0, dx < 0))


def move_of(action: str) -> Tuple[int, int]:
    """Effector: a 4-flag action (north, east, south, west) as a unit move; opposites cancel."""
    n, e, s, w = (c == '1' for c in action)
    return int(e) - int(w), int(n) - int(s)


def walk(start: Cell, move: Tuple[int, int], cells: int, light: Cell, width: int,
         height: int) -> Cell:
    """
    Return where a robot at ``start`` ends after ``cells`` cells along ``move`` (the move rule).

    It stops at the grid's edge and on the light's cell (it caught the light).
    """
    dx, dy = move
    x, y = start
    for _ in range(cells):
        nx, ny = min(max(x + dx, 0), width - 1), min(max(y + dy, 0), height - 1)
        if (nx, ny) == (x, y):
            break
        x, y = nx, ny
        if (x, y) == light:
            break
    return x, y


def episode_outcome(light: Cell, robots, goal: Cell) -> Optional[str]:
    """Return how an episode ends with these positions: 'caught', 'goal' or None (it goes on)."""
    light = tuple(light)
    if light in (tuple(r) for r in robots):
        return 'caught'
    return 'goal' if light == tuple(goal) else None


def observation_of(state: dict, emergency_distance: int) -> str:
    """LCS-C's 5-bit message in a world state: the emergency bit, then the light's direction."""
    robots, light = state['robots'], state['light']
    heard = distance(light, state['goal']) <= emergency_distance
    return ('1' if heard else '0') + sense(robots[active_robot(robots, light)], light)


def _emergency_distance():
    return dataclasses.field(default=4, metadata={
        'doc': 'the emergency is heard when the light is this close to the goal',
        'read_only': True, 'range': Range(0)})


@dataclasses.dataclass(frozen=True)
class Hearing:
    """When the emergency is heard: LCS-C and the trainer check an observation by the world's."""

    emergency_distance: int = _emergency_distance()

    def __post_init__(self):
        """Check the value; raise ``ValueError`` naming it."""
        value = self.emergency_distance
        if not isinstance(value, int) or isinstance(value, bool):
            raise ParameterError('emergency_distance', f'value {value!r} is invalid')
        check_ranges(self)


@dataclasses.dataclass(frozen=True)
class WorldConfig:
    """The world's parameters (the ``world.*`` parameters of the world node)."""

    env_type: int = dataclasses.field(default=1, metadata={
        'doc': 'environment type: 1 one robot, fixed start; 2 one robot, random start; '
               '3 three robots, fixed starts; 4 three robots, random starts', 'read_only': True,
        'range': Range(min(ENV_TYPES), max(ENV_TYPES))})
    width: int = dataclasses.field(default=20, metadata={
        'doc': 'grid width (cells)', 'read_only': True, 'range': Range(2)})
    height: int = dataclasses.field(default=20, metadata={
        'doc': 'grid height (cells)', 'read_only': True, 'range': Range(2)})
    goal: Tuple[int, int] = dataclasses.field(default=(10, 10), metadata={
        'doc': 'goal cell [x, y]', 'read_only': True})
    light_move_probability: float = dataclasses.field(default=0.5, metadata={
        'doc': 'probability that the light moves in a step', 'read_only': True,
        'range': Range(0, 1)})
    emergency_distance: int = _emergency_distance()
    robot_starts: Tuple[Cell, ...] = dataclasses.field(
        default=((0, 0), (19, 0), (0, 19)),
        metadata={'doc': 'fixed robot starts, flat [x0, y0, x1, y1, x2, y2]', 'read_only': True})

    def __post_init__(self):
        """Check every value; raise ``ValueError`` naming the first bad one."""
        def need(ok, name):
            if not ok:
                raise ParameterError(name, f'value {getattr(self, name)!r} is invalid')

        object.__setattr__(self, 'goal', tuple(self.goal))
        object.__setattr__(self, 'robot_starts', tuple(tuple(c) for c in self.robot_starts))
        for name in ('env_type', 'width', 'height', 'emergency_distance'):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool), name)
        need(isinstance(self.light_move_probability, (int, float)), 'light_move_probability')
        check_ranges(self)
        need(len(self.goal) == 2 and self.inside(self.goal), 'goal')
        robots = ENV_TYPES[self.env_type][0]
        need(self.width * self.height >= robots + 2, 'width')  # room for robots, goal, light
        need(len(self.robot_starts) >= robots
             and all(len(c) == 2 and self.inside(c) and c != self.goal
                     for c in self.robot_starts), 'robot_starts')

    def inside(self, cell) -> bool:
        """Whether ``cell`` is on the grid."""
        return all(isinstance(v, int) for v in cell) and 0 <= cell[0] < self.width \
            and 0 <= cell[1] < self.height


class StepResult(NamedTuple):
    """What one world step did."""

    robot: Cell          # where the active robot ended
    light: Cell          # where the light ended
    outcome: Optional[str]   # None, 'caught' or 'goal' (the episode ended)
    episode_steps: int   # steps of the episode that ended (0 if none ended)


class World:
    """The simulated world; ``apply(action, cells)`` runs one step."""

    def __init__(self, config: WorldConfig = WorldConfig(), seed=None):
        self.config = config
        self._rng = np.random.default_rng(seed)
        self.step = 0
        self.episode = 0
        self.episode_step = 0
        self.light: Cell = (0, 0)
        self.robots: list = []
        self._reset()

    @property
    def goal(self) -> Cell:
        """Return the goal cell."""
        return self.config.goal

    def active(self) -> int:
        """Return the index of the active robot: the one nearest the light (lowest on a tie)."""
        return active_robot(self.robots, self.light)

    def emergency(self) -> bool:
        """Whether the emergency sound is heard: the light is near the goal."""
        return self.observation()[0] == '1'

    def observation(self) -> str:
        """LCS-C's 5-bit environmental message: emergency bit, then the light's direction."""
        return observation_of(self.state(), self.config.emergency_distance)

    def apply(self, move: Tuple[int, int], cells: int) -> StepResult:
        """
        Move the active robot ``cells`` cells along ``move`` (unit dx, dy); then the light.

        The robot stops at the grid's edge and on the light's cell (it caught the light).
        """
        i = self.active()
        x, y = walk(self.robots[i], move, cells, self.light, self.config.width,
                    self.config.height)
        self.robots[i] = (x, y)
        outcome = 'caught' if self.light in self.robots else None  # the light moves no more
        if outcome is None:
            self._move_light()
            outcome = episode_outcome(self.light, self.robots, self.goal)
        result = StepResult((x, y), self.light, outcome,
                            self.episode_step + 1 if outcome else 0)
        self.step += 1
        self.episode_step += 1
        if outcome:
            self.episode += 1
            self._reset()
        return result

    def state(self) -> dict:
        """Return the positions as plain data."""
        return {'step': self.step, 'episode': self.episode, 'goal': self.goal,
                'light': self.light, 'robots': list(self.robots), 'active': self.active()}

    def snapshot(self) -> dict:
        """Return everything needed to go on from here: positions, counters, the RNG."""
        return {'step': self.step, 'episode': self.episode, 'episode_step': self.episode_step,
                'light': list(self.light), 'robots': [list(r) for r in self.robots],
                'rng': self._rng.bit_generator.state}

    def restore(self, snapshot: dict) -> None:
        """Go on from a ``snapshot()``; raise ``ValueError`` (changing nothing) if it is bad."""
        try:
            light = tuple(snapshot['light'])
            robots = [tuple(r) for r in snapshot['robots']]
            counters = [snapshot[k] for k in ('step', 'episode', 'episode_step')]
            rng = np.random.default_rng()
            rng.bit_generator.state = snapshot['rng']
        except (KeyError, TypeError, ValueError, OverflowError) as e:
            raise ValueError(f'invalid world snapshot: {e}') from None
        cells = [light, *robots]
        if len(robots) != ENV_TYPES[self.config.env_type][0] \
                or not all(len(c) == 2 and self.config.inside(c) for c in cells) \
                or not all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                           for v in counters):
            raise ValueError('invalid world snapshot: positions or counters')
        self.light, self.robots, self._rng = light, robots, rng
        self.step, self.episode, self.episode_step = counters

    def _move_light(self) -> None:
        if self._rng.random() >= self.config.light_move_probability:
            return
        here = distance(self.light, self.goal)
        options = [(self.light[0] + dx, self.light[1] + dy) for dx, dy in _NEIGHBOURS]
        options = [c for c in options
                   if self.config.inside(c) and distance(c, self.goal) < here]
        self.light = options[int(self._rng.integers(len(options)))]

    def _random_cell(self, taken) -> Cell:
        while True:
            cell = (int(self._rng.integers(self.config.width)),
                    int(self._rng.integers(self.config.height)))
            if cell not in taken:
                return cell

    def _reset(self) -> None:
        count, random_starts = ENV_TYPES[self.config.env_type]
        taken = {self.goal}
        if random_starts:
            self.robots = []
            for _ in range(count):
                self.robots.append(self._random_cell(taken))
                taken.add(self.robots[-1])
        else:
            self.robots = list(self.config.robot_starts[:count])
            taken.update(self.robots)
        self.light = self._random_cell(taken)
        self.episode_step = 0
