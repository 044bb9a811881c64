"""Round trips of every message <-> core value conversion, and strict refusal of bad input."""

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion, Twist, TwistStamped, Vector3
import pytest
from rmlgs_ros import contract
from rmlgs_ros import conversions as cv
from rmlgs_ros.core.reinforcement import performance_line, ReinforcementProgram
from std_msgs.msg import Float64MultiArray, Header, UInt32MultiArray


@pytest.mark.parametrize('step, bits', [(0, '10100'), (cv.MAX_STEP, '0110'), (7, '1')])
def test_bits_round_trip(step, bits):
    """A step and its bits come back as they went, with a labelled layout."""
    msg = cv.bits_to_ros(step, bits)
    assert cv.bits_from_ros(msg, len(bits)) == (step, bits)
    assert msg.layout.dim[0].label.startswith('step,')
    assert msg.layout.dim[0].size == len(bits) + 1


@pytest.mark.parametrize('data, length', [
    ([3, 1, 0, 1], 4), ([3, 1, 0, 1, 1, 0], 4), ([], 1), ([3, 2, 0, 0, 0], 4),
    ([2 ** 31, 1, 0, 0, 0], 4), ([2 ** 32 - 1, 1], 1)])
def test_bits_refused(data, length):
    """Wrong length, a bit other than 0/1, a step above 2**31-1: ValueError."""
    msg = UInt32MultiArray(data=data)
    with pytest.raises(ValueError):
        cv.bits_from_ros(msg, length)


def test_wrong_layout_refused():
    """A message with another layout is refused; one with none is read (ros2 topic pub)."""
    msg = cv.bits_to_ros(3, '0110')
    assert cv.bits_from_ros(UInt32MultiArray(data=list(msg.data)), 4) == (3, '0110')
    other = UInt32MultiArray(data=list(msg.data))
    other.layout = cv.LAYOUTS['episode']
    with pytest.raises(ValueError):
        cv.bits_from_ros(other, 4)


def test_reward_round_trip_and_refusals():
    """[step, reward] comes back; NaN, inf, a fractional step and a large reward are refused."""
    assert cv.reward_from_ros(cv.reward_to_ros(12, -20.0)) == (12, -20.0)
    for data in ([1.0, math.nan], [1.0, math.inf], [1.5, 3.0], [-1.0, 3.0], [math.nan, 3.0],
                 [2.0 ** 31, 3.0], [1.0], [1.0, 2.0, 3.0]):
        with pytest.raises(ValueError):
            cv.reward_from_ros(Float64MultiArray(data=data))
    with pytest.raises(ValueError):
        cv.reward_from_ros(cv.reward_to_ros(1, 5.0), limit=4.0)
    with pytest.raises(ValueError):
        cv.reward_to_ros(1, math.nan)


def test_episode_and_step_done_round_trip():
    """The episode (outcome as an enum) and step_done come back; bad values are refused."""
    for outcome in cv.OUTCOMES:
        msg = cv.episode_to_ros(4, outcome, 9, 120)
        assert cv.episode_from_ros(msg) == {'episode': 4, 'outcome': outcome, 'steps': 9,
                                            'end_step': 120}
    for data in ([4, 3, 9, 120], [4, 1, 0, 120], [4, 1, 200, 120], [4, 1, 9], [4, 1, 9, 2 ** 31]):
        with pytest.raises(ValueError):
            cv.episode_from_ros(UInt32MultiArray(data=data))
    assert cv.step_done_from_ros(cv.step_done_to_ros(cv.MAX_STEP)) == cv.MAX_STEP
    for data in ([], [1, 2], [2 ** 31]):
        with pytest.raises(ValueError):
            cv.step_done_from_ros(UInt32MultiArray(data=data))


def test_performance_round_trip():
    """performance_data carries the summary's figures with labels; none yet is NaN -> None."""
    program = ReinforcementProgram()
    assert cv.performance_from_ros(cv.performance_to_ros(0, program.summary()))['lcs_c'] == \
        (None, None)
    for i in range(60):
        program.score(True, 'lcs_1', i % 3 == 0)
    program.episode_end('caught')
    got = cv.performance_from_ros(cv.performance_to_ros(59, program.summary()))
    assert got['step'] == 59 and got['episodes'] == 1 and got['caught'] == 1
    assert got['lcs_1'] == (program.performance['lcs_1'].cumulative,
                            program.performance['lcs_1'].last_block)
    assert got['lcs_2'] == (None, None)
    labels = cv.LAYOUTS['performance'].dim[0].label.split(',')
    assert labels[:3] == ['step', 'lcs_c_all', 'lcs_c_last50']
    bad = Float64MultiArray(data=[1.0] * (len(labels) - 1))
    with pytest.raises(ValueError):
        cv.performance_from_ros(bad)


def test_state_and_move_round_trip():
    """The geometry types carry the step in header.stamp; bad poses and moves are refused."""
    state = {'goal': (10, 10), 'light': (3, 4), 'robots': [(0, 0), (19, 0), (0, 19)]}
    step, back = cv.state_from_ros(cv.state_to_ros(42, state))
    assert step == 42 and back == {**state, 'robots': list(state['robots'])}
    msg = cv.state_to_ros(1, state)
    msg.poses[1].position.x = math.nan
    with pytest.raises(ValueError):
        cv.state_from_ros(msg)
    assert cv.move_from_ros(cv.move_to_ros(5, (1, -1), 2), 2) == (5, (1, -1), 2)
    for x, y in ((math.nan, 0.0), (math.inf, 0.0), (1.5, 0.0), (3.0, 0.0), (1.0, 2.0)):
        msg = cv.move_to_ros(5, (0, 0), 1)
        msg.twist.linear.x, msg.twist.linear.y = x, y
        with pytest.raises(ValueError):
            cv.move_from_ros(msg, 2)
    msg = cv.move_to_ros(5, (1, 0), 1)
    msg.header.stamp.nanosec = 5
    with pytest.raises(ValueError):
        cv.move_from_ros(msg, 2)


def test_contract_types_match_the_conversions():
    """Every conversion builds the type the contract names for its topic."""
    t = contract.TOPICS
    assert isinstance(cv.bits_to_ros(0, '10100'), t[contract.OBSERVATION][0])
    assert isinstance(cv.reward_to_ros(0, 3.0), t['lcs_1/reward'][0])
    assert isinstance(cv.episode_to_ros(0, 'goal', 1, 0), t[contract.EPISODE][0])
    assert isinstance(cv.step_done_to_ros(0), t[contract.STEP_DONE][0])
    assert isinstance(cv.performance_to_ros(0, ReinforcementProgram().summary()),
                      t[contract.PERFORMANCE_DATA][0])


def test_grant_round_trip_and_refusals():
    """A flow-control grant comes back as it went; a wrong length or step is refused."""
    assert cv.grant_from_ros(cv.grant_to_ros(1, 525)) == (1, 525)
    assert cv.grant_from_ros(UInt32MultiArray(data=[0, 7])) == (0, 7)  # no layout (topic pub)
    for data in ([1], [1, 2, 3]):
        with pytest.raises(ValueError):
            cv.grant_from_ros(UInt32MultiArray(data=data))
    with pytest.raises(ValueError):
        cv.grant_to_ros(0, cv.MAX_STEP + 1)


# --- the instruments: the bucket brigade's payment, population samples, flat performance ----

@pytest.mark.parametrize('step, amount', [(0, 2.0), (cv.MAX_STEP, -0.5), (9, 0.0)])
def test_payment_round_trip(step, amount):
    """A payment [step, amount] comes back as it went, labelled ``step,amount``."""
    msg = cv.payment_to_ros(step, amount)
    assert msg.layout.dim[0].label == 'step,amount'
    assert isinstance(msg, contract.TOPICS[contract.PAYMENT][0])
    assert cv.payment_from_ros(msg) == (step, amount)
    assert cv.payment_from_ros(Float64MultiArray(data=[step, amount])) == (step, amount)


@pytest.mark.parametrize('data, limit', [
    ([1.0], math.inf), ([1.0, 2.0, 3.0], math.inf), ([1.5, 2.0], math.inf),
    ([-1.0, 2.0], math.inf), ([1.0, math.nan], math.inf), ([1.0, math.inf], math.inf),
    ([1.0, 2000.0], 1000.0), ([2.0 ** 31, 1.0], math.inf)])
def test_payment_refused(data, limit):
    """Wrong length, a step that is no step, an amount not finite or too large: ValueError."""
    with pytest.raises(ValueError):
        cv.payment_from_ros(Float64MultiArray(data=data), limit)
    with pytest.raises(ValueError):
        cv.reward_from_ros(Float64MultiArray(data=[1.0, 2.0], layout=cv.LAYOUTS['payment']))
    with pytest.raises(ValueError):
        cv.payment_to_ros(1, math.nan)


def test_population_round_trip():
    """The core's population rows come back as they went (the LCS named by the topic)."""
    from rmlgs_ros.core.experiment import Experiment
    from rmlgs_ros.core.roles import POPULATION_FIELDS
    from rmlgs_ros.core.world import WorldConfig
    experiment = Experiment(WorldConfig(env_type=3), seed=4)
    experiment.run(400)
    assert len(experiment.population) >= 6
    for row in experiment.population:
        msg = cv.population_to_ros(row)
        assert msg.layout.dim[0].label == ','.join(POPULATION_FIELDS[1:])
        assert isinstance(msg, contract.TOPICS[contract.lcs_topic(row['lcs'], 'population')][0])
        assert cv.population_from_ros(msg, row['lcs']) == row


@pytest.mark.parametrize('index, value', [
    (0, 1.5), (2, -1.0), (3, 500.0), (4, 1.2), (4, math.nan), (5, math.inf), (8, 2.0 ** 31)])
def test_population_refused(index, value):
    """A count that is no count, more distinct rules than rules, a specificity above 1."""
    good = [100.0, 99.0, 400.0, 300.0, 0.5, 10.0, 20.0, 1.0, 5.0]
    assert cv.population_from_ros(Float64MultiArray(data=good), 'lcs_1')['size'] == 400
    data = list(good)
    data[index] = value
    with pytest.raises(ValueError):
        cv.population_from_ros(Float64MultiArray(data=data), 'lcs_1')
    with pytest.raises(ValueError):
        cv.population_from_ros(Float64MultiArray(data=good[:-1]), 'lcs_1')


def test_flat_performance_round_trip():
    """A flat run's performance (measures flat and system) has a layout of its own."""
    from rmlgs_ros.core.reinforcement import FLAT_MEASURES
    program = ReinforcementProgram(measures=FLAT_MEASURES)
    for ok in (True, False, True):
        program.score_flat(ok)
    program.episode_end('caught')
    msg = cv.performance_to_ros(3, program.summary())
    assert msg.layout.dim[0].label.startswith('step,flat_all,flat_last50,system_all')
    back = cv.performance_from_ros(msg)
    assert back['flat'] == back['system'] == (2 / 3, None)
    assert (back['step'], back['episodes'], back['caught']) == (3, 1, 1)
    assert 'lcs_c' not in back
    assert 'flat: all=0.667' in performance_line(3, program.summary())


def test_messages_equal_what_the_constructors_build():
    """The conversions build their messages faster, but the same ones as the constructors."""
    header = Header(stamp=Time(sec=7, nanosec=0), frame_id=cv.FRAME)
    cells = [(10, 10), (3, 4), (0, 0), (19, 0)]
    state = {'goal': cells[0], 'light': cells[1], 'robots': cells[2:]}
    assert cv.state_to_ros(7, state) == PoseArray(header=header, poses=[
        Pose(position=Point(x=float(x), y=float(y)), orientation=Quaternion(w=1.0))
        for x, y in cells])
    assert cv.move_to_ros(7, (0, -1), 2) == TwistStamped(
        header=header, twist=Twist(linear=Vector3(y=-2.0), angular=Vector3()))
    assert cv.bits_to_ros(7, '10100') == UInt32MultiArray(
        layout=cv.LAYOUTS['observation'], data=[7, 1, 0, 1, 0, 0])
    assert cv.reward_to_ros(7, -20.0) == Float64MultiArray(
        layout=cv.LAYOUTS['reward'], data=[7.0, -20.0])
    assert cv.step_done_to_ros(7) == UInt32MultiArray(layout=cv.LAYOUTS['step_done'], data=[7])
    assert cv.episode_to_ros(2, 'caught', 9, 7) == UInt32MultiArray(
        layout=cv.LAYOUTS['episode'], data=[2, 1, 9, 7])
    assert cv.grant_to_ros(0, 7) == UInt32MultiArray(layout=cv.LAYOUTS['grant'], data=[0, 7])
    for msg in (cv.state_to_ros(7, state), cv.move_to_ros(7, (1, 0), 1), cv.bits_to_ros(7, '1')):
        repr(msg)  # every field is set (an unset one raises)
