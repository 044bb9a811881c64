"""
Tests of the RMLGS world (rmlgs_ros.core.world): detectors, effectors, robots, light, episodes.

Every test gives its WorldConfig in full, so a change of a default does not change it; the
positions are set by hand where a test needs an exact outcome.
"""

import signal

import numpy as np
import pytest
from rmlgs_ros.core.world import distance, ENV_TYPES, move_of, sense, World, WorldConfig

STARTS = ((0, 0), (19, 0), (0, 19))


def config(**values):
    """Return a 20 x 20 WorldConfig with the goal at (10, 10), overridden by ``values``."""
    base = {'env_type': 1, 'width': 20, 'height': 20, 'goal': (10, 10),
            'light_move_probability': 0.5, 'emergency_distance': 4, 'robot_starts': STARTS}
    base.update(values)
    return WorldConfig(**base)


def world(seed=0, **values):
    """Return a World of ``config(**values)``."""
    return World(config(**values), seed=seed)


def place(w, robots, light):
    """Put the robots and the light of ``w`` on the given cells."""
    w.robots = list(robots)
    w.light = light


# --- detectors and effectors -----------------------------------------------------------------

@pytest.mark.parametrize('light, flags', [
    ((5, 8), '1000'), ((7, 9), '1100'), ((9, 5), '0100'), ((6, 4), '0110'), ((5, 0), '0010'),
    ((2, 1), '0011'), ((0, 5), '0001'), ((4, 6), '1001'), ((5, 5), '0000'), ((6, 6), '1100'),
    ((19, 6), '1100'), ((4, 19), '1001'),
])
def test_sense_flags_north_east_south_west(light, flags):
    """sense() gives N, E, S, W flags for the 8 directions and '0000' for the same cell."""
    assert sense((5, 5), light) == flags


@pytest.mark.parametrize('action, move', [
    ('0000', (0, 0)), ('1000', (0, 1)), ('0100', (1, 0)), ('0010', (0, -1)), ('0001', (-1, 0)),
    ('1100', (1, 1)), ('0110', (1, -1)), ('0011', (-1, -1)), ('1001', (-1, 1)),
    ('1010', (0, 0)), ('0101', (0, 0)), ('1111', (0, 0)), ('1101', (0, 1)), ('1110', (1, 0)),
    ('0111', (0, -1)), ('1011', (-1, 0)),
])
def test_move_of_cancels_opposites(action, move):
    """move_of() turns the 4 flags into a unit move; north/south and east/west cancel."""
    assert move_of(action) == move


def test_sense_then_move_goes_toward_the_light():
    """Moving along the sensed direction always reduces the Chebyshev distance by one."""
    for light in [(x, y) for x in range(11) for y in range(11) if (x, y) != (5, 5)]:
        dx, dy = move_of(sense((5, 5), light))
        assert distance((5 + dx, 5 + dy), light) == distance((5, 5), light) - 1


def test_distance_is_chebyshev():
    """distance() is max(|dx|, |dy|)."""
    assert distance((0, 0), (3, 7)) == 7
    assert distance((4, 4), (1, 2)) == 3
    assert distance((2, 2), (2, 2)) == 0


# --- moving the robot ------------------------------------------------------------------------

def test_robot_moves_one_or_two_cells():
    """The active robot moves ``cells`` cells along the move (LCS-1: 1, LCS-2: 2)."""
    w = world(light_move_probability=0.0)
    place(w, [(5, 5)], (12, 14))
    result = w.apply((1, 1), 1)
    assert result.robot == (6, 6) and w.robots == [(6, 6)]
    assert result.light == (12, 14) and result.outcome is None and result.episode_steps == 0
    result = w.apply((1, 1), 2)
    assert result.robot == (8, 8)
    assert w.apply((0, -1), 2).robot == (8, 6)
    assert w.apply((-1, 0), 1).robot == (7, 6)
    assert w.apply((0, 0), 2).robot == (7, 6)
    assert w.step == 5 and w.episode_step == 5 and w.episode == 0


@pytest.mark.parametrize('start, move, cells, end', [
    ((0, 0), (-1, -1), 1, (0, 0)), ((0, 0), (-1, 0), 2, (0, 0)), ((19, 5), (1, 0), 2, (19, 5)),
    ((18, 5), (1, 0), 2, (19, 5)), ((5, 18), (0, 1), 2, (5, 19)), ((5, 1), (0, -1), 2, (5, 0)),
    ((19, 19), (1, 1), 2, (19, 19)), ((1, 1), (-1, -1), 2, (0, 0)),
])
def test_robot_is_clipped_at_the_edges(start, move, cells, end):
    """The robot never leaves the grid."""
    w = world(light_move_probability=0.0)
    place(w, [start], (10, 12))
    assert w.apply(move, cells).robot == end


@pytest.mark.parametrize('light, move', [((6, 6), (1, 1)), ((7, 7), (1, 1)), ((5, 6), (0, 1))])
def test_robot_stops_on_the_light_and_catches_it(light, move):
    """A move onto the light's cell stops there (even mid 2-cell move): caught, new episode."""
    w = world(light_move_probability=1.0)
    place(w, [(5, 5)], light)
    w.apply((0, 0), 1)      # the light moves one cell toward (10, 10) ...
    w.light = light         # ... put it back: this episode is now 1 step old
    result = w.apply(move, 2)
    assert result.robot == light and result.light == light
    assert result.outcome == 'caught' and result.episode_steps == 2
    assert w.episode == 1 and w.episode_step == 0 and w.step == 2
    assert w.robots == [(0, 0)]                       # the fixed start of the new episode
    assert w.light not in ((10, 10), (0, 0))


def test_light_stepping_onto_the_robot_is_caught():
    """The light moving onto the robot's cell is a catch too."""
    w = world(light_move_probability=1.0)
    place(w, [(11, 11)], (12, 12))   # the light's only cell nearer the goal is the robot's
    result = w.apply((0, 0), 1)
    assert result.outcome == 'caught' and result.light == (11, 11) and result.robot == (11, 11)
    assert w.episode == 1 and w.episode_step == 0


def test_episode_ends_when_the_light_reaches_the_goal():
    """The light reaching the goal ends the episode with 'goal'; a new episode starts."""
    w = world(light_move_probability=1.0)
    place(w, [(0, 0)], (13, 7))        # 3 cells from the goal: it arrives on the 3rd step
    assert w.apply((0, 0), 1).outcome is None
    assert distance(w.light, (10, 10)) == 2
    assert w.apply((0, 0), 1).outcome is None
    assert distance(w.light, (10, 10)) == 1
    result = w.apply((0, 0), 1)
    assert result.outcome == 'goal' and result.light == (10, 10) and result.episode_steps == 3
    assert w.episode == 1 and w.episode_step == 0 and w.step == 3
    assert w.light != (10, 10) and w.robots == [(0, 0)]


# --- the light -------------------------------------------------------------------------------

def test_light_never_moves_away_from_the_goal():
    """Within an episode the light's distance to the goal never grows; it moves one cell."""
    w = world(seed=3, env_type=2)
    gen = np.random.default_rng(4)
    moves = [(dx, dy) for dx in (-1, 0, 1) for dy in (-1, 0, 1)]
    episodes = 0
    for _ in range(3000):
        episode, light = w.episode, w.light
        result = w.apply(moves[int(gen.integers(9))], int(gen.integers(1, 3)))
        if w.episode == episode:
            before = distance(light, (10, 10))
            assert distance(w.light, (10, 10)) in (before, before - 1)
            assert distance(w.light, light) <= 1
        else:
            episodes += 1
            assert distance(result.light, light) <= 1
            assert distance(result.light, (10, 10)) <= distance(light, (10, 10))
    assert episodes > 50


def test_light_move_probability_zero_and_one():
    """Probability 0: the light never moves; 1: it gets one cell nearer the goal every step."""
    w = world(light_move_probability=0.0)
    place(w, [(0, 0)], (17, 3))
    for _ in range(300):
        assert w.apply((0, 0), 1).outcome is None
        assert w.light == (17, 3)
    w = world(light_move_probability=1.0, seed=1)
    for _ in range(500):
        episode, before = w.episode, distance(w.light, (10, 10))
        result = w.apply((0, 0), 1)
        if w.episode == episode:
            assert distance(w.light, (10, 10)) == before - 1
        else:
            assert result.outcome == 'caught' or distance(result.light, (10, 10)) == 0


def test_light_moves_with_the_configured_probability():
    """With probability 0.3 the light moves in about 30% of the steps."""
    w = world(light_move_probability=0.3, seed=2)
    moved = 0
    for _ in range(4000):
        episode, light = w.episode, w.light
        w.apply((0, 0), 1)   # the robot stays in its corner: an episode ends only at the goal
        moved += w.light != light if w.episode == episode else 1
    assert 0.27 < moved / 4000 < 0.33


@pytest.mark.parametrize('emergency_distance', [0, 1, 4, 7])
def test_emergency_exactly_within_the_distance(emergency_distance):
    """emergency() is true exactly when distance(light, goal) <= emergency_distance."""
    w = world(emergency_distance=emergency_distance)
    for x in range(20):
        for y in range(20):
            place(w, [(0, 0)], (x, y))
            near = max(abs(x - 10), abs(y - 10)) <= emergency_distance
            assert w.emergency() == near
            assert w.observation() == ('1' if near else '0') + sense((0, 0), (x, y))


# --- robots, environment types, episodes -----------------------------------------------------

def episode_starts(w, steps=400):
    """Run ``w`` with the robot still; return (robots, light) at the start of each episode."""
    starts = [(list(w.robots), w.light)]
    for _ in range(steps):
        episode = w.episode
        w.apply((0, 0), 1)
        if w.episode != episode:
            starts.append((list(w.robots), w.light))
    return starts


@pytest.mark.parametrize('env_type, count, random_starts', [
    (1, 1, False), (2, 1, True), (3, 3, False), (4, 3, True)])
def test_environment_types(env_type, count, random_starts):
    """Types 1-4 have 1/1/3/3 robots; fixed starts are robot_starts, random ones vary."""
    assert ENV_TYPES[env_type] == (count, random_starts)
    w = world(seed=env_type, env_type=env_type, light_move_probability=1.0)
    starts = episode_starts(w)
    assert len(starts) > 30
    for robots, light in starts:
        assert len(robots) == count
        assert (10, 10) not in robots and light != (10, 10) and light not in robots
        assert len(set(robots)) == count
        assert all(0 <= x < 20 and 0 <= y < 20 for x, y in robots + [light])
        if not random_starts:
            assert robots == list(STARTS[:count])
    if random_starts:
        assert len({tuple(robots) for robots, _ in starts}) > len(starts) // 2
    assert len({light for _, light in starts}) > 10


def test_three_robots_the_nearest_is_active_and_only_it_moves():
    """With 3 robots the one nearest the light (lowest index on a tie) is active and moves."""
    w = world(env_type=3, light_move_probability=0.0)
    place(w, [(10, 12), (13, 15), (0, 0)], (10, 16))        # distances 4, 3, 16
    assert w.active() == 1
    assert w.observation() == '0' + sense((13, 15), (10, 16))
    result = w.apply((-1, 1), 1)
    assert result.robot == (12, 16) and w.robots == [(10, 12), (12, 16), (0, 0)]
    place(w, [(12, 15), (8, 15), (10, 19)], (10, 16))       # distances 2, 2, 3: a tie
    assert w.active() == 0
    w.apply((-1, 0), 2)
    assert w.robots == [(10, 15), (8, 15), (10, 19)]
    place(w, [(3, 3), (16, 16), (10, 9)], (10, 12))         # distances 9, 6, 3
    assert w.active() == 2
    assert w.observation() == '1' + sense((10, 9), (10, 12))
    assert w.state()['active'] == 2


def test_episode_counters():
    """Each StepResult that ends an episode reports that episode's length; the counters agree."""
    w = world(seed=5, env_type=4)
    gen = np.random.default_rng(6)
    lengths, steps, current = [], 0, 0
    for _ in range(2000):
        result = w.apply((int(gen.integers(-1, 2)), int(gen.integers(-1, 2))), 1)
        steps += 1
        current += 1
        assert w.step == steps
        if result.outcome:
            assert result.outcome in ('caught', 'goal')
            assert result.episode_steps == current
            lengths.append(current)
            current = 0
        else:
            assert result.episode_steps == 0
        assert w.episode == len(lengths) and w.episode_step == current
    assert sum(lengths) + current == 2000 and len(lengths) > 20


def run_world(seed, steps=500):
    """Run a type-4 world on seeded random moves; return its results and final state."""
    w = world(seed=seed, env_type=4)
    gen = np.random.default_rng(99)
    results = [w.apply((int(gen.integers(-1, 2)), int(gen.integers(-1, 2))),
                       int(gen.integers(1, 3))) for _ in range(steps)]
    return results, w.state()


def test_same_seed_same_world():
    """The same seed gives the same world; another seed a different one."""
    assert run_world(7) == run_world(7)
    assert run_world(7) != run_world(8)
    assert World(config(env_type=2), seed=[1, 2]).state() == \
        World(config(env_type=2), seed=[1, 2]).state()


def test_state_is_plain_data():
    """state() reports step, episode, goal, light, robots and the active robot."""
    w = world(env_type=3)
    state = w.state()
    assert set(state) == {'step', 'episode', 'goal', 'light', 'robots', 'active'}
    assert state['goal'] == (10, 10) and state['robots'] == list(STARTS)
    assert state['step'] == 0 and state['episode'] == 0


# --- configuration ---------------------------------------------------------------------------

BAD_CONFIGS = [
    ('env_type', {'env_type': 0}), ('env_type', {'env_type': 5}),
    ('env_type', {'env_type': '1'}), ('width', {'width': 1}), ('width', {'width': -3}),
    ('width', {'width': 2.5}), ('height', {'height': 1}), ('height', {'height': None}),
    ('emergency_distance', {'emergency_distance': -1}),
    ('emergency_distance', {'emergency_distance': 1.5}),
    ('emergency_distance', {'emergency_distance': True}), ('env_type', {'env_type': True}),
    ('env_type', {'env_type': 2.0}),
    ('light_move_probability', {'light_move_probability': 1.5}),
    ('light_move_probability', {'light_move_probability': -0.1}),
    ('light_move_probability', {'light_move_probability': float('nan')}),
    ('light_move_probability', {'light_move_probability': '0.5'}),
    ('goal', {'goal': (20, 10)}), ('goal', {'goal': (-1, 0)}), ('goal', {'goal': (1, 2, 3)}),
    ('goal', {'goal': (1.0, 2.0)}),
    ('robot_starts', {'robot_starts': ((10, 10),)}),
    ('robot_starts', {'robot_starts': ((0, 20),)}),
    ('robot_starts', {'env_type': 3, 'robot_starts': ((0, 0), (1, 1))}),
    ('robot_starts', {'env_type': 3, 'robot_starts': ((0, 0), (1, 1), (10, 10))}),
]


@pytest.mark.parametrize('name, values', BAD_CONFIGS,
                         ids=[','.join(f'{k}={v!r}' for k, v in values.items())
                              for _, values in BAD_CONFIGS])
def test_world_config_names_the_bad_parameter(name, values):
    """Every invalid value raises ValueError naming the parameter."""
    with pytest.raises(ValueError, match=rf'parameter {name}\b'):
        config(**values)


def test_world_config_accepts_lists_and_small_grids():
    """Lists are accepted for cells (as from YAML) and a 2 x 2 grid works for one robot."""
    c = config(goal=[3, 4], robot_starts=[[0, 0], [1, 1], [2, 2]])
    assert c.goal == (3, 4) and c.robot_starts == ((0, 0), (1, 1), (2, 2))
    w = World(config(width=2, height=2, goal=(1, 1), robot_starts=((0, 0),)), seed=0)
    assert w.light in ((1, 0), (0, 1))


class _Timeout(Exception):
    """The code under test did not return in time."""


@pytest.mark.parametrize('env_type', [3, 4])
def test_grid_without_room_for_the_light_is_refused(env_type):
    """
    A grid with no free cell for the light (goal + 3 robots fill 2 x 2) is a config error.

    Today WorldConfig accepts it and World() then loops forever looking for a free cell; the
    alarm turns that hang into a failure.
    """
    def timeout(signum, frame):
        raise _Timeout('World() did not return within 0.5 s')

    previous = signal.signal(signal.SIGALRM, timeout)
    signal.setitimer(signal.ITIMER_REAL, 0.5)
    try:
        with pytest.raises(ValueError, match='parameter (width|height|robot_starts)'):
            World(config(env_type=env_type, width=2, height=2, goal=(1, 1),
                         robot_starts=((0, 0), (1, 0), (0, 1))), seed=0)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
