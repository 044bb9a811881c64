"""
The text of the step-loop messages (``std_msgs/String`` payloads), pure and strict.

Every message of the step loop carries its step number, so a late, repeated or stale message is
recognised: ``step=12 bits=10100`` (a message or an action), ``step=12 reward=3.0``. The
performance line is labelled for ``ros2 topic echo /performance``.
"""

from __future__ import annotations

import math
import re
from typing import Optional

from rmlgs_ros.core.classifier import check_bits
from rmlgs_ros.core.reinforcement import MEASURES

MAX_STEP = 2 ** 31 - 1
_BITS = re.compile(r'step=(\d{1,10}) bits=(\S+)')
_REWARD = re.compile(r'step=(\d{1,10}) reward=(\S+)')
_MEASURE = re.compile(r'(\w+): all=(\S+) last50=(\S+)')


def _step(text: str) -> int:
    step = int(text)
    if step > MAX_STEP:
        raise ValueError(f'step {step} is out of range')
    return step


def bits_text(step: int, bits: str) -> str:
    """Return the text of a message or an action for ``step``."""
    return f'step={step} bits={bits}'


def parse_bits(text: str, length: int):
    """Return ``(step, bits)`` from ``bits_text``; raise ``ValueError`` if it is malformed."""
    match = _BITS.fullmatch(text) if isinstance(text, str) else None
    if not match:
        raise ValueError(f'malformed message {text!r:.80}: expected "step=<n> bits=<0/1...>"')
    return _step(match[1]), check_bits(match[2], length)


def reward_text(step: int, reward: float) -> str:
    """Return the text of a reward (> 0) or punishment (< 0) for ``step``."""
    return f'step={step} reward={reward!r}'


def parse_reward(text: str, limit: float = math.inf):
    """Return ``(step, reward)``; raise ``ValueError`` if malformed, not finite or > ``limit``."""
    match = _REWARD.fullmatch(text) if isinstance(text, str) else None
    if not match:
        raise ValueError(f'malformed reward {text!r:.80}: expected "step=<n> reward=<number>"')
    try:
        reward = float(match[2])
    except ValueError:
        raise ValueError(f'malformed reward {text!r:.80}: not a number') from None
    if not math.isfinite(reward) or abs(reward) > limit:
        raise ValueError(f'reward {reward!r} refused: not finite or above {limit}')
    return _step(match[1]), reward


def _fmt(value: Optional[float]) -> str:
    return '-' if value is None else f'{value:.3f}'


def performance_text(step: int, summary: dict) -> str:
    """Return the labelled performance line of a ``ReinforcementProgram.summary()``."""
    parts = [f'step={step}']
    for name in MEASURES:
        p = summary['performance'][name]
        parts.append(f'{name}: all={_fmt(p["cumulative"])} last50={_fmt(p["last_block"])}')
    rate = summary['catch_rate']
    parts.append(f'episodes={summary["episodes"]} caught={summary["caught"]} '
                 f'catch_rate={_fmt(rate)}')
    return ' | '.join(parts)


def parse_performance(text: str) -> dict:
    """Return ``{'step': n, 'lcs_c': (all, last50), ...}`` from ``performance_text``."""
    def value(v):
        return None if v == '-' else float(v)

    result = {'step': int(text.split(' |', 1)[0].split('=', 1)[1])}
    for name, cumulative, last in _MEASURE.findall(text):
        result[name] = (value(cumulative), value(last))
    for key in ('episodes', 'caught', 'catch_rate'):
        match = re.search(rf'\b{key}=(\S+)', text)
        result[key] = value(match[1]) if match else None
    return result


_EPISODE = re.compile(r'episode=(\d+) outcome=(caught|goal) steps=(\d+) end_step=(\d+)')


def episode_text(episode: int, outcome: str, steps: int, end_step: int) -> str:
    """Return the text of an ended episode."""
    return f'episode={episode} outcome={outcome} steps={steps} end_step={end_step}'


def parse_episode(text: str) -> dict:
    """Return ``{'episode', 'outcome', 'steps', 'end_step'}``; raise ``ValueError`` if bad."""
    match = _EPISODE.fullmatch(text) if isinstance(text, str) else None
    if not match:
        raise ValueError(f'malformed episode {text!r:.80}')
    return {'episode': int(match[1]), 'outcome': match[2], 'steps': int(match[3]),
            'end_step': int(match[4])}
