"""
A live terminal view of the RMLGS world, in the paper's notation (no ROS needed).

``render`` draws one frame (the README says what each mark is); ``LiveView`` keeps the current
episode's trail from the step records and redraws at most every ``every`` steps.
"""

import sys
from typing import Iterable, Optional, Tuple

from rmlgs_ros.report.reader import DEFAULT_GRID

CLEAR = '\x1b[H\x1b[2J'
MARKS = {'light': '+', 'lcs_1': '_', 'lcs_2': '^'}
LEGEND = 'G goal  L light  R/1-3 robot (* active)  + light moved  _ LCS-1 move  ^ LCS-2 move'


def _cell(value) -> Tuple[int, int]:
    return int(value[0]), int(value[1])


def robot_glyph(index: int, count: int, active: bool) -> str:
    """Return the two characters of a robot: ``R`` for a lone robot, else its number (1-based)."""
    glyph = 'R' if count == 1 else str(index + 1)[-1]
    return glyph + ('*' if active and count > 1 else ' ')


def render(record: dict, width: int, height: int, goal, trail: Iterable = ()) -> str:
    """
    Return one frame: a status line, the grid (north up, x east) and the legend.

    ``trail``: ``((x, y), mark)`` pairs, later ones drawn over earlier ones, and the goal, the
    light and the robots over them.
    """
    cells = [['. '] * width for _ in range(height)]

    def put(cell, text):
        x, y = _cell(cell)
        if 0 <= x < width and 0 <= y < height:
            cells[y][x] = text

    for cell, mark in trail:
        put(cell, mark + ' ')
    put(goal, 'G ')
    put(record['light'], 'L ')
    robots = record['robots']
    active = record.get('active', 0)
    for i, robot in enumerate(robots):
        put(robot, robot_glyph(i, len(robots), i == active))
    pad = len(str(height - 1))
    border = ' ' * (pad + 1) + '+' + '-' * (2 * width + 1) + '+'
    ticks = ''.join(f'{x:<2}' if x % 5 == 0 else '  ' for x in range(width))
    return '\n'.join([status_line(record), border,
                      *(f'{y:>{pad}} | ' + ''.join(cells[y]) + '|' for y in range(height)[::-1]),
                      border, ' ' * (pad + 3) + ticks.rstrip(), LEGEND])


def status_line(record: dict) -> str:
    """Return the frame's first line: step, positions, the switch's choice and the move."""
    robots = record['robots']
    active = record.get('active', 0)
    parts = [f'step {record.get("step", "?")}']
    if 'episode' in record:
        parts.append(f'episode {record["episode"]}')
    parts.append('light ({}, {})'.format(*_cell(record['light'])))
    parts.append('robot {}{} ({}, {})'.format(
        'R' if len(robots) == 1 else active + 1, '' if len(robots) == 1 else ' active',
        *_cell(robots[active])))
    if record.get('lcs'):
        emergency = record.get('observation', '?')[0] == '1'
        parts.append(f'{"emergency, " if emergency else ""}LCS-C -> '
                     f'{record["lcs"].replace("lcs_", "LCS-")} move {record.get("action", "?")}')
    return '  '.join(parts)


def move_trail(before: dict, after: dict) -> list:
    """
    Return the trail marks of the step from record ``before`` to the next record ``after``.

    ``+`` on the light's old cell if it moved; ``_`` (LCS-1) or ``^`` (LCS-2) on the cells the
    active robot left.
    """
    marks = []
    light, new_light = _cell(before['light']), _cell(after['light'])
    i = before.get('active', 0)
    old, new = _cell(before['robots'][i]), _cell(after['robots'][i])
    if old != new:
        mark = MARKS.get(before.get('lcs'), '_')
        dx, dy = (new[0] > old[0]) - (new[0] < old[0]), (new[1] > old[1]) - (new[1] < old[1])
        cell = old
        while cell != new and len(marks) < 2:
            marks.append((cell, mark))
            cell = (cell[0] + dx, cell[1] + dy)
    if light != new_light:
        marks.append((light, MARKS['light']))
    return marks


def _jump(a, b) -> int:
    """Return how many cells apart two cells are (the larger of the two axes)."""
    return max(abs(a[0] - b[0]), abs(a[1] - b[1]))


def same_episode(before: dict, after: dict) -> bool:
    """Whether two consecutive records can belong to one episode (no reset between them)."""
    i = before.get('active', 0)
    return len(before['robots']) == len(after['robots']) \
        and _jump(_cell(before['light']), _cell(after['light'])) <= 1 \
        and all(_jump(old, new) <= (2 if j == i else 0)
                for j, (old, new) in enumerate(zip(before['robots'], after['robots'])))


class LiveView:
    """
    Redraws the world in a terminal as step records arrive.

    ``update(record)`` takes every record in order and draws a frame once ``every`` steps have
    passed; on a terminal a frame replaces the last. ``episode_end(end_step)`` starts a new trail
    after that step; without it, a reset is told by the positions jumping.
    """

    def __init__(self, width: int, height: int, every: int = 1, out=None, goal=None):
        if every < 1:
            raise ValueError(f'every: expected at least 1, got {every!r}')
        self.width, self.height, self.every = width, height, every
        self.out = sys.stdout if out is None else out
        self.goal = goal
        self.trail = []
        self.frames = 0
        self.episode = 0
        self._last: Optional[dict] = None
        self._drawn_step: Optional[int] = None
        self._ends = set()
        isatty = getattr(self.out, 'isatty', None)
        self.tty = bool(isatty and isatty())

    def episode_end(self, end_step: int) -> None:
        """Note that an episode ended with step ``end_step`` (the next record starts a trail)."""
        self._ends.add(int(end_step))

    def update(self, record: dict) -> bool:
        """Take the next step record; return whether a frame was drawn."""
        last = self._last
        if last is not None:
            ended = last.get('outcome') or last.get('step') in self._ends
            if ended or not same_episode(last, record):
                self.trail = []
                self.episode += 1
            else:
                self.trail.extend(move_trail(last, record))
        self._ends = {s for s in self._ends if s >= record.get('step', 0)}
        self._last = record
        step = record.get('step', 0)
        if self._drawn_step is None or step - self._drawn_step >= self.every:
            self.draw()
            return True
        return False

    def draw(self) -> None:
        """Draw the latest record now (nothing before the first record)."""
        if self._last is None:
            return
        record = dict(self._last, episode=self.episode)
        goal = self.goal if self.goal is not None else record.get('goal', DEFAULT_GRID[2])
        frame = render(record, self.width, self.height, goal, self.trail)
        if self.tty:
            self.out.write(CLEAR + frame + '\n')
        else:
            self.out.write(('\n' if self.frames else '') + frame + '\n')
        self.out.flush()
        self.frames += 1
        self._drawn_step = record.get('step', 0)
