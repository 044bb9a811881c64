"""The live terminal view: cells, trail marks and redrawing (no ROS)."""

import io

import pytest
from rmlgs_ros.core.experiment import Experiment
from rmlgs_ros.core.world import WorldConfig
from rmlgs_ros.report.live import CLEAR, LiveView, move_trail, render
from rmlgs_ros.report.reader import grid_size


def grid(frame, height):
    """Return ``{(x, y): two characters}`` of a frame's grid."""
    lines = frame.strip('\n').splitlines()[2:2 + height]
    cells = {}
    for row, line in enumerate(lines):
        y = height - 1 - row
        label, body = line.split('|', 1)
        assert int(label) == y
        body = body[1:-1]
        for x in range(len(body) // 2):
            cells[(x, y)] = body[2 * x:2 * x + 2]
    return cells


def record(light, robots, active=0, step=5, lcs='lcs_1', action='1000', observation='01000'):
    return {'step': step, 'goal': [10, 10], 'light': list(light),
            'robots': [list(r) for r in robots], 'active': active, 'lcs': lcs,
            'action': action, 'observation': observation}


def test_render_puts_everything_on_its_cell():
    trail = [((3, 3), '+'), ((4, 4), '_'), ((5, 5), '^'), ((7, 2), '+'), ((7, 2), '^')]
    frame = render(record((6, 7), [(1, 2), (15, 0), (0, 19)], active=1), 20, 20, (10, 10),
                   trail)
    cells = grid(frame, 20)
    assert len(cells) == 400
    assert cells[(10, 10)] == 'G '
    assert cells[(6, 7)] == 'L '
    assert cells[(1, 2)] == '1 '
    assert cells[(15, 0)] == '2*'
    assert cells[(0, 19)] == '3 '
    assert cells[(3, 3)] == '+ ' and cells[(4, 4)] == '_ ' and cells[(5, 5)] == '^ '
    assert cells[(7, 2)] == '^ '  # the later mark wins
    marked = {c for c, v in cells.items() if v != '. '}
    assert marked == {(10, 10), (6, 7), (1, 2), (15, 0), (0, 19), (3, 3), (4, 4), (5, 5),
                      (7, 2)}
    assert frame.splitlines()[0].startswith('step 5')
    assert 'robot 2 active (15, 0)' in frame.splitlines()[0]


def test_render_one_robot_and_a_small_grid():
    frame = render(record((0, 0), [(4, 2)]), 5, 3, (2, 1), [])
    cells = grid(frame, 3)
    assert cells[(4, 2)] == 'R ' and cells[(0, 0)] == 'L ' and cells[(2, 1)] == 'G '
    assert sum(v != '. ' for v in cells.values()) == 3


def test_robots_are_drawn_over_the_goal_and_marks():
    frame = render(record((10, 10), [(3, 3)]), 20, 20, (10, 10), [((3, 3), '+')])
    cells = grid(frame, 20)
    assert cells[(10, 10)] == 'L ' and cells[(3, 3)] == 'R '


def test_move_trail_marks_the_cells_left():
    before = record((9, 9), [(2, 2)], lcs='lcs_2', action='1100')
    after = record((10, 9), [(4, 4)])
    assert move_trail(before, after) == [((2, 2), '^'), ((3, 3), '^'), ((9, 9), '+')]
    before = record((9, 9), [(2, 2)], lcs='lcs_1')
    after = record((9, 9), [(2, 3)])
    assert move_trail(before, after) == [((2, 2), '_')]
    assert move_trail(before, before) == []


def test_grid_size_reads_the_parameter_file():
    text = 'world:\n  ros__parameters:\n    world.width: 12\n    world.height: 8\n' \
           '    world.goal: [3, 4]\n'
    assert grid_size(text) == (12, 8, (3, 4))
    assert grid_size('') == (20, 20, (10, 10))
    assert grid_size(None) == (20, 20, (10, 10))


def test_live_view_draws_an_experiment():
    """Every frame shows the record's cells; the trail restarts with each episode."""
    experiment = Experiment(WorldConfig(env_type=3), seed=1)
    out = io.StringIO()
    view = LiveView(20, 20, every=1, out=out)
    frames, episodes, previous = [], 0, None
    for _ in range(300):
        rec = experiment.step()
        assert view.update(rec)
        frames.append(out.getvalue())
        out.seek(0)
        out.truncate()
        cells = grid(frames[-1], 20)
        assert cells[tuple(rec['light'])] == 'L '
        for i, robot in enumerate(rec['robots']):
            assert cells[tuple(robot)][0] == str(i + 1)
            assert cells[tuple(robot)][1] == ('*' if i == rec['active'] else ' ')
        if previous is not None and 'outcome' not in previous:
            covered = {tuple(r) for r in rec['robots']} | {tuple(rec['light']), (10, 10)}
            for cell, mark in dict(move_trail(previous, rec)).items():
                if cell not in covered:
                    assert cells[cell] == mark + ' '
        if previous is not None and 'outcome' in previous:
            episodes += 1
            assert view.trail == []
        previous = rec
    assert episodes == experiment.program.episodes - ('outcome' in previous)
    assert view.episode == episodes
    assert view.frames == 300
    assert not any(CLEAR in f for f in frames)
    assert all(f.startswith('\n') for f in frames[1:])  # frames apart by a blank line


def test_live_view_every_and_episode_end():
    out = io.StringIO()
    view = LiveView(20, 20, every=10, out=out)
    drawn = [view.update(record((5, 5), [(1, 1)], step=s)) for s in range(25)]
    assert [s for s, d in enumerate(drawn) if d] == [0, 10, 20]
    assert view.frames == 3
    view.update(record((5, 5), [(1, 2)], step=25))
    assert view.trail == [((1, 1), '_')]
    view.episode_end(25)
    view.update(record((5, 6), [(1, 3)], step=26))
    assert view.trail == [] and view.episode == 1
    with pytest.raises(ValueError):
        LiveView(20, 20, every=0)


class Tty(io.StringIO):
    def isatty(self):
        return True


def test_live_view_clears_a_terminal():
    out = Tty()
    view = LiveView(20, 20, out=out)
    view.update(record((5, 5), [(1, 1)], step=0))
    view.update(record((5, 5), [(1, 1)], step=1))
    assert out.getvalue().count(CLEAR) == 2
    assert out.getvalue().startswith(CLEAR)
