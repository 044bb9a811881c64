"""
A Holland / Goldberg style learning classifier system (the paper's section 3).

Rules have a ternary condition over ``{0, 1, #}``, a binary action and a strength. Every cycle the
rules that match the message bid in an auction, ``B = c_bid * (bid1 + bid2 * specificity) * S``
(the prose's "function of strength and specificity"; equation 1 is ``bid2 = 0``), with effective
bid ``EB = B + N(0, sigma_bid)``. The highest effective bid wins. The winner classifiers (every
matching rule with the winner's action, ``action_set``) pay equation 1's bid ``c_bid * bid1 * S``
(``pay_specificity``: the whole ``B``) and share the reward (``R > 0``) or punishment
(``R < 0``) that arrives before the next cycle: ``S(t + 1) = S(t) - B(t) + R(t) - T(t)`` where
``T`` is the life tax (every rule, every cycle) plus the bid tax (every bidder). When the winner is
rewarded, the other matching rules pay their bid and lose ``others_punishment``; a general rule
that is punished is removed (in a deterministic task it is overgeneral).

Covering (``cover_all_actions``): with specific covering (``cover_p_hash`` 0) a rule for every
action no specific matching rule advocates, so an untried action outbids a punished one; with
general covering a rule for every action no matching rule advocates, none once a matching rule is
proven right (rewarded, never punished).

Discovery is a genetic algorithm. With ``ga_niche`` it runs in the reinforced action set
every ``ga_period`` cycles, as in XCS: two parents by roulette on strength, single-point
crossover, mutation of a position to ``#`` or to the message's bit (the offspring match the
message and advocate the set's action). A rule that is right in many messages is in many action
sets, so it breeds more: that is the pressure towards general rules. Offspring start as untried
rules (``offspring_strength`` x the lower of their parents' mean strength and
``initial_strength``); a child an experienced right parent covers is dropped, and the most general
experienced right rule of a rewarded action set removes the general rules it covers
(``subsume_after``); a child the record shows wrong is dropped (``ga_drop_known_wrong``), and
a general rule rewarded on one message wins on no other (``prove_generality``). Without
``ga_niche`` the paper's GA breeds ``ga_fraction`` of the whole store. Copies are dropped and
replacement spares experienced rules (``protect_experienced``). Each rule counts the times it
was rewarded and punished. ``PRESETS`` names parameter sets: ``default`` (the niche GA),
``paper`` (the paper's mechanisms only) and ``panmictic`` (the default with the paper's GA).

The store is held as numpy arrays (a condition is a pair of 64-bit masks: which positions care, and
their values), so matching and taxation are vectorised over the whole store.
"""

from __future__ import annotations

import bisect
import collections
import dataclasses
import itertools
import math
import re
from typing import Iterable, NamedTuple, Optional

import numpy as np

from rmlgs_ros.core.errors import check_ranges, ParameterError, Range
from rmlgs_ros.core.files import read_data, write_arrays, write_json

FORMAT = 'rmlgs_ros.classifier_system/1'
MAX_BITS = 64
REPLACEMENTS = ('crowding', 'weakest')
COUNTERS = ('cycles', 'no_match', 'covered', 'ga_runs', 'offspring', 'removed', 'rewards',
            'punishments', 'unrewarded')
_BINARY = re.compile('[01]+')
_TERNARY = re.compile('[01#]+')


class NoPendingActionError(RuntimeError):
    """A reward arrived when no action was waiting for one."""


class Cycle(NamedTuple):
    """One cycle served from the message list."""

    message: str
    action: Optional[str]
    tag: object


class Rule(NamedTuple):
    """One classifier, as read from the store."""

    condition: str
    action: str
    strength: float
    specificity: int
    rewarded: int = 0   # times it was in a rewarded action set
    punished: int = 0   # times it was punished (in a punished action set, or as another action)


_ONE = np.array(1, np.int64)  # a 0-d array: numpy adds it to an array quicker than a Python int
_SYMBOLS = np.frombuffer(b'01#', np.uint8)  # _decode's symbols 0, 1, 2 as characters
_MATCHES_KEPT = 4096  # messages whose match sets are kept while their rules do not change
_UNKNOWN = ~np.uint64(0)  # a rule's ``_varied`` when its first reward was not watched
_FORGET_ONE_BY_ONE = 64  # at most this many kept sets and changed rules are checked one by one


class _Match:
    """The rules that match one message, as the store is now (``ClassifierSystem._matching``)."""

    __slots__ = ('rules', 'specificity', 'actions', 'specific', 'general', 'full', 'checked',
                 'factor', 'sets')

    def __init__(self, system: 'ClassifierSystem', bits: int):
        n = system._n
        self.rules = np.flatnonzero(((system._value[:n] ^ np.uint64(bits))
                                     & system._care[:n]) == 0)
        self.specificity = system._spec[self.rules]
        self.actions = system._action[self.rules]
        is_specific = self.specificity == system.condition_bits
        self.specific = self.rules[is_specific]
        self.general = self.rules[~is_specific]
        self.full = -1  # ClassifierSystem._changes when covering had nothing to do here
        self.checked = False  # no general rule is known wrong here (``_remove_known_wrong``)
        self.factor = (None, None)  # (params, c_bid * (bid1 + bid2 * specificity) of the rules)
        self.sets = {}  # the winner classifiers of each winner (``split``)

    def bid_factor(self, p: 'Params') -> np.ndarray:
        """Return ``c_bid * (bid1 + bid2 * specificity)`` of the rules under the params ``p``."""
        if self.factor[0] is not p:
            self.factor = p, p.c_bid * (p.bid1 + p.bid2 * self.specificity)
        return self.factor[1]

    def split(self, system: 'ClassifierSystem', k: int, action_set: bool) -> tuple:
        """
        Return what the winner ``k`` (a position in ``rules``) makes of the rules.

        The positions of the winner classifiers (``action_set``: every rule with its action;
        else ``k`` alone; ``_selector``), their store indices, the indices of the rules with
        another action, the winner's action as a string and what a reward changes
        (``ClassifierSystem._targets``).
        """
        key = int(self.actions[k]) if action_set else -1 - k
        found = self.sets.get(key)
        if found is None:
            same = self.actions == self.actions[k]
            positions = np.flatnonzero(same) if action_set else np.array([k])
            winners, others = self.rules[positions], self.rules[~same]
            found = self.sets[key] = (_selector(positions), winners, others,
                                      system._action_string(self.actions[k]),
                                      system._targets(winners, others))
        return found


def _selector(indices: np.ndarray):
    """Return ``indices``, or its one index as an int (numpy indexes by an int far quicker)."""
    return int(indices[0]) if indices.size == 1 else indices


def _covers(care: int, value: int, other_care: int, other_value: int) -> bool:
    """Whether condition (care, value) matches every message the other condition matches."""
    return (care & ~other_care) == 0 and ((value ^ other_value) & care) == 0


def _need(ok, what: str) -> None:
    """Raise ``ValueError`` naming what is invalid in a rule store unless ``ok``."""
    if not ok:
        raise ValueError(f'invalid rule store: {what}')


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclasses.dataclass(frozen=True)
class Params:
    """
    Every parameter of the classifier system, with SCS-like defaults.

    Bidding: ``c_bid``, ``bid1``, ``bid2`` (per non-``#`` position), ``sigma_bid`` (noise).
    Taxes: ``tax_life`` (every rule, every cycle) and ``tax_bid`` (every bidder), as fractions
    of strength. Store: ``initial_size`` random rules of ``initial_strength``, at most
    ``max_size``; with ``punish_removes`` a rule is removed as soon as a punishment takes it below
    ``strength_floor`` (and any rule below it when the GA runs). The other mechanisms
    (``action_set`` ... ``remove_known_wrong``) are described on their fields. ``p_hash`` is the
    chance of a ``#`` in a random
    initial condition; ``covering`` makes a rule of ``initial_strength`` with a random action
    when nothing matches, each position ``#`` with probability ``cover_p_hash``.
    GA: every ``ga_period`` cycles (0: never), in the reinforced action set (``ga_niche``,
    two offspring) or over the whole store (``ga_fraction`` of it), by roulette-wheel
    selection, single-point crossover (``p_crossover``) and mutation (``p_mutation`` per
    position); offspring get ``offspring_strength`` times the lower of
    their parents' mean strength and ``initial_strength`` and are added while the store has
    room, then replace weak rules by
    ``replacement``: ``'crowding'`` (SCS: the most similar of ``crowding_factor``
    weakest-of-``crowding_subpop`` candidates) or ``'weakest'``. ``message_list_size`` bounds
    the message list. With ``learning`` off the winner is the highest bid without noise and no
    strength changes (a trained controller).
    """

    c_bid: float = dataclasses.field(default=0.1, metadata={
        'doc': 'bid coefficient C_bid: B = c_bid * (bid1 + bid2 * specificity) * S',
        'range': Range(0, 1, open_lo=True)})
    bid1: float = dataclasses.field(default=1.0, metadata={
        'doc': 'constant part of the bid', 'range': Range(0)})
    bid2: float = dataclasses.field(default=0.25, metadata={
        'doc': 'bid per specific (non-#) condition position', 'range': Range(0)})
    sigma_bid: float = dataclasses.field(default=0.075, metadata={
        'doc': 'standard deviation of the Gaussian noise on the bid', 'range': Range(0)})
    tax_life: float = dataclasses.field(default=0.0001, metadata={
        'doc': 'life tax: fraction of strength taken from every rule every cycle',
        'range': Range(0, 1, open_hi=True)})
    tax_bid: float = dataclasses.field(default=0.01, metadata={
        'doc': 'bid tax: fraction of strength taken from every bidder',
        'range': Range(0, 1, open_hi=True)})
    initial_strength: float = dataclasses.field(default=10.0, metadata={
        'doc': 'strength of initial and covering rules', 'range': Range(0, open_lo=True)})
    initial_size: int = dataclasses.field(default=50, metadata={
        'doc': 'number of random rules at start', 'range': Range(0)})
    max_size: int = dataclasses.field(default=400, metadata={
        'doc': 'largest rule store', 'read_only': True, 'range': Range(1)})
    strength_floor: float = dataclasses.field(
        default=0.0, metadata={
            'doc': 'with punish_removes: a rule a punishment takes below this is removed'})
    p_hash: float = dataclasses.field(default=0.8, metadata={
        'doc': 'probability of # in an initial random condition', 'range': Range(0, 1)})
    covering: bool = dataclasses.field(
        default=True, metadata={'doc': 'create a rule when no rule matches'})
    cover_p_hash: float = dataclasses.field(default=0.0, metadata={
        'doc': 'probability of # in a covering condition', 'range': Range(0, 1)})
    ga_period: int = dataclasses.field(default=1, metadata={
        'doc': ('the GA runs every ga_period cycles (0: no GA): with ga_niche in the reinforced '
                'action set, else over the whole store'), 'range': Range(0)})
    ga_niche: bool = dataclasses.field(default=True, metadata={'doc': (
        'the GA breeds two offspring from the reinforced action set (roulette on strength, '
        'mutation to # or the message bit, so they match it): general rules that are right in '
        'more messages are in more action sets and breed more (false: ga_fraction of the whole '
        "store is bred, the paper's panmictic GA)")})
    ga_fraction: float = dataclasses.field(default=0.2, metadata={
        'doc': 'without ga_niche: fraction of the store bred per GA run', 'range': Range(0, 1)})
    p_crossover: float = dataclasses.field(default=1.0, metadata={
        'doc': 'probability of single-point crossover per pair', 'range': Range(0, 1)})
    p_mutation: float = dataclasses.field(default=0.02, metadata={
        'doc': 'probability of mutation per position', 'range': Range(0, 1)})
    offspring_strength: float = dataclasses.field(default=1.0, metadata={
        'doc': ("offspring strength: this fraction of the parents' mean strength, at most of "
                'initial_strength (an untried rule)'), 'range': Range(0, 1, open_lo=True)})
    replacement: str = dataclasses.field(default='crowding', metadata={
        'doc': "which rules offspring replace: 'crowding' or 'weakest'"})
    crowding_factor: int = dataclasses.field(default=3, metadata={
        'doc': 'crowding: candidate subpopulations per offspring', 'range': Range(1)})
    crowding_subpop: int = dataclasses.field(default=3, metadata={
        'doc': 'crowding: rules per subpopulation', 'range': Range(1)})
    message_list_size: int = dataclasses.field(default=16, metadata={
        'doc': 'capacity of the message list', 'read_only': True, 'range': Range(1)})
    learning: bool = dataclasses.field(default=True, metadata={
        'doc': 'learn (false: a trained controller, highest bid wins, nothing changes)'})
    action_set: bool = dataclasses.field(default=True, metadata={'doc': (
        "reinforce the winner classifiers: every matching rule that advocates the winner's "
        'action pays its bid and gets the reward (false: the winner alone)')})
    others_punishment: float = dataclasses.field(default=20.0, metadata={'doc': (
        'when the winner is rewarded, every matching rule that advocates another action pays '
        'its bid and loses this much (0: off; the paper: punishment for the others)'),
        'range': Range(0)})
    cover_all_actions: bool = dataclasses.field(default=True, metadata={'doc': (
        'covering makes a rule for every action that no specific matching rule advocates, so '
        'untried actions outbid punished ones (with cover_p_hash > 0: that no matching rule '
        'advocates, and none once a matching rule is proven right; false: one rule with a '
        'random action when nothing matches; actions wider than 8 bits always so)')})
    punish_removes: bool = dataclasses.field(default=False, metadata={'doc': (
        'a rule that a punishment takes below strength_floor is removed at once, and the GA '
        'removes every rule below it (false: removal is left to replacement)')})
    protect_experienced: bool = dataclasses.field(default=False, metadata={'doc': (
        'replacement (GA offspring, covering into a full store) spares tried rules that were '
        'never punished and tried specific rules (the record of what was tried)')})
    remove_punished_general: bool = dataclasses.field(default=True, metadata={'doc': (
        'a general rule (one with a #) is removed when it is punished: in a deterministic task a '
        'rule wrong on a message it matches is overgeneral (specific rules stay, as the record '
        'of what was tried)')})
    pay_specificity: bool = dataclasses.field(default=False, metadata={'doc': (
        'winners pay the whole bid c_bid * (bid1 + bid2 * specificity) * S (false: they pay '
        "equation 1's c_bid * bid1 * S, and specificity only ranks the auction)")})
    ga_drop_copies: bool = dataclasses.field(default=True, metadata={'doc': (
        'an offspring identical to a rule in the store (or to an earlier offspring) is dropped')})
    subsume_after: int = dataclasses.field(default=20, metadata={'doc': (
        'GA subsumption: an offspring is dropped when a parent with its action, rewarded at '
        'least this many times and never punished, covers its condition (0: off)'),
        'range': Range(0)})
    prove_generality: bool = dataclasses.field(default=True, metadata={'doc': (
        'a rewarded general rule wins an auction on a message other than that of its first '
        'reward only once it has been rewarded on two different messages: until then its '
        'generality is untested (if nothing else matches, it bids as usual)')})
    ga_drop_known_wrong: bool = dataclasses.field(default=True, metadata={'doc': (
        'the niche GA drops an offspring that the specific rules of a message it matches show '
        "wrong there (as remove_known_wrong would remove it before that message's auction)")})
    remove_known_wrong: bool = dataclasses.field(default=False, metadata={'doc': (
        'before the auction, a general matching rule is removed when the specific rules of the '
        'message show its action wrong there (a punished, never rewarded one with that action, '
        'or a rewarded, never punished one with another): overgeneral, found without a mistake')})

    def __post_init__(self):
        """Check every value; raise ``ValueError`` naming the first bad one."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type == 'bool':
                ok = isinstance(value, bool)
            elif f.type == 'int':
                ok = isinstance(value, int) and not isinstance(value, bool)
            elif f.type == 'float':
                ok = _is_number(value)
            else:
                ok = isinstance(value, str)
            if not ok:
                raise ParameterError(f.name, f'expected {f.type}, got {value!r}')
        check_ranges(self)
        checks = {
            'bid2': self.bid1 + self.bid2 > 0,
            'initial_size': self.initial_size <= self.max_size,
            'replacement': self.replacement in REPLACEMENTS,
        }
        for name, ok in checks.items():
            if not ok:
                raise ParameterError(name, f'value {getattr(self, name)!r} is out of range')

    @classmethod
    def from_dict(cls, values: dict) -> 'Params':
        """Build from a mapping; unknown names are an error."""
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - names)
        if unknown:
            raise ValueError(f'unknown classifier-system parameter(s): {", ".join(unknown)}')
        values = {k: float(v) if isinstance(v, int) and not isinstance(v, bool)
                  and cls.__dataclass_fields__[k].type == 'float' else v
                  for k, v in values.items()}
        return cls(**values)

    def to_dict(self) -> dict:
        """Return the parameters as a plain dict."""
        return dataclasses.asdict(self)

    @classmethod
    def preset(cls, name: str, **overrides) -> 'Params':
        """Return the preset ``name`` (``PRESETS``), with ``overrides`` on top."""
        if name not in PRESETS:
            raise ValueError(f'unknown preset {name!r}: expected one of {", ".join(PRESETS)}')
        return cls.from_dict({**PRESETS[name], **overrides})


PRESETS = {
    # The engine's defaults: the paper's mechanisms and the additions that do the learning, with
    # the niche GA (in the reinforced action set, every cycle) and subsumption: the GA that
    # discovers general rules where generalisation pays (the multiplexer). A child's generality
    # is proven on two messages before it answers others, and a child the record shows wrong
    # is not added: where generalisation does not pay (LCS-1, LCS-2), it costs no mistake.
    'default': {},
    # The paper's mechanisms and nothing else: ternary rules with strength, the auction with
    # noise on equation 1's bid (B = c_bid * S), the winner alone pays and is reinforced (reward
    # and punishment), life and bid tax, a random initial population, and the panmictic GA
    # (roulette selection, crossover, mutation; SCS crowding replacement) as the only discovery,
    # into a store that grows to max_size. No covering and none of the additions. The GA and
    # store values are the best of a small sweep (docs/results.md, the presets).
    'paper': {
        'bid2': 0.0, 'covering': False, 'cover_all_actions': False, 'action_set': False,
        'others_punishment': 0.0, 'punish_removes': False, 'protect_experienced': False,
        'remove_punished_general': False, 'pay_specificity': False, 'ga_drop_copies': False,
        'remove_known_wrong': False, 'ga_niche': False, 'ga_period': 25, 'subsume_after': 0,
        'prove_generality': False, 'ga_drop_known_wrong': False, 'offspring_strength': 0.5,
        'initial_size': 400, 'max_size': 800, 'p_hash': 0.33, 'p_mutation': 0.1},
    # The default's additions with the paper's panmictic GA (every 100 cycles over the whole
    # store) in place of the niche GA: a GA that discovers nothing here (docs/results.md). Its
    # overgeneral children need the removal of known-wrong rules and the protection of
    # experienced ones, or proven rules are forgotten.
    'panmictic': {'ga_niche': False, 'ga_period': 100, 'offspring_strength': 0.5,
                  'subsume_after': 0, 'prove_generality': False, 'ga_drop_known_wrong': False,
                  'remove_known_wrong': True, 'protect_experienced': True},
}


def check_bits(message, length: int, alphabet=_BINARY, what='message') -> str:
    """Return ``message`` if it is a string of ``length`` symbols of ``alphabet``, else raise."""
    if not isinstance(message, str) or len(message) != length or not alphabet.fullmatch(message):
        symbols = '0/1/#' if alphabet is _TERNARY else '0/1'
        raise ValueError(f'{what} {message!r}: expected {length} characters of {symbols}')
    return message


class MessageList:
    """A bounded queue of messages: several may be posted at once, one is served per cycle."""

    def __init__(self, capacity: int, length: int):
        self.capacity = capacity
        self.length = length
        self._queue = collections.deque()

    def post(self, messages: Iterable[str], tag=None) -> None:
        """Queue all of ``messages`` (each with ``tag``), or none if any is bad or won't fit."""
        messages = [check_bits(m, self.length) for m in messages]
        if len(self._queue) + len(messages) > self.capacity:
            raise ValueError(f'message list full: {len(self._queue)} queued, {len(messages)} more '
                             f'would exceed its capacity of {self.capacity}')
        self._queue.extend((m, tag) for m in messages)

    def pop(self):
        """Return the oldest ``(message, tag)``, or None when the list is empty."""
        return self._queue.popleft() if self._queue else None

    def clear(self) -> None:
        """Forget every queued message."""
        self._queue.clear()

    def __len__(self):
        return len(self._queue)

    def __iter__(self):
        return iter(self._queue)


def _popcount(x: np.ndarray) -> np.ndarray:
    if hasattr(np, 'bitwise_count'):
        return np.bitwise_count(x).astype(np.int64)
    return np.unpackbits(x.astype('>u8').view(np.uint8).reshape(-1, 8), axis=1).sum(1)


class ClassifierSystem:
    """
    A classifier system over ``condition_bits``-bit messages and ``action_bits``-bit actions.

    ``act(message)`` runs one cycle (auction, payment, taxes, and the GA when due) and returns
    the winner's action; ``reinforce(reward)`` pays the reward to that winner before the next
    cycle.
    ``post(messages)`` and ``step()`` use the message list instead of calling ``act`` directly.
    """

    def __init__(self, condition_bits: int, action_bits: int, params: Optional[Params] = None,
                 seed=None):
        for name, bits in (('condition_bits', condition_bits), ('action_bits', action_bits)):
            if not isinstance(bits, int) or not 1 <= bits <= MAX_BITS:
                raise ValueError(f'{name}: expected an integer from 1 to {MAX_BITS}, got {bits!r}')
        self.condition_bits = condition_bits
        self.action_bits = action_bits
        self.params = params if params is not None else Params()
        self._rng = np.random.default_rng(seed)
        self._cshift = np.arange(condition_bits - 1, -1, -1, dtype=np.uint64)
        self._ashift = np.arange(action_bits - 1, -1, -1, dtype=np.uint64)
        self._allocate(self.params.max_size)
        self._pending: Optional[int] = None
        self._pending_bits = 0  # the message of the pending cycle (the niche GA's)
        self._last_bid: Optional[float] = None
        self.counters = dict.fromkeys(COUNTERS, 0)
        self.messages = MessageList(self.params.message_list_size, condition_bits)
        self._add_random(self.params.initial_size)

    # --- reading the store -------------------------------------------------------------------

    @property
    def size(self) -> int:
        """Return the number of rules in the store."""
        return self._n

    @property
    def pending(self) -> bool:
        """Whether an action is waiting for its reward."""
        return self._pending is not None

    @property
    def last_bid(self) -> Optional[float]:
        """Return the bid ``B`` of the last winner (learning off: the bid it made, not paid)."""
        return self._last_bid

    @property
    def pending_winner(self) -> Optional[Rule]:
        """Return the winner whose reward is awaited, as it is now (None when nothing is)."""
        return None if self._pending is None else self._rules(np.array([self._pending]))[0]

    @property
    def winner_is_offspring(self) -> bool:
        """Whether the pending winner was made by the GA (False when nothing is pending)."""
        return self._pending is not None and bool(self._offspring[self._pending])

    def rules(self) -> list:
        """Return every rule, in store order."""
        return self._rules(np.arange(self._n))

    def strongest(self, k: int = 10) -> list:
        """Return the ``k`` strongest rules, strongest first."""
        return self._rules(np.argsort(-self._strength[:self._n], kind='stable')[:k])

    def match(self, message: str) -> np.ndarray:
        """Return the store indices of the rules whose condition matches ``message``."""
        return self._matching(int(check_bits(message, self.condition_bits), 2)).rules.copy()

    def bids(self, indices) -> np.ndarray:
        """Return the deterministic bids ``B`` of the rules at ``indices``."""
        p = self.params
        return p.c_bid * (p.bid1 + p.bid2 * self._spec[indices]) * self._strength[indices]

    # --- changing the store ------------------------------------------------------------------

    def add_rule(self, condition: str, action: str, strength: Optional[float] = None) -> int:
        """Add one rule (replacing the weakest when the store is full); return its index."""
        check_bits(condition, self.condition_bits, _TERNARY, 'condition')
        check_bits(action, self.action_bits, what='action')
        if strength is None:
            strength = self.params.initial_strength
        if not _is_number(strength):
            raise ValueError(f'strength {strength!r}: expected a finite number')
        care, value = self._encode_condition(condition)
        return self._insert(care, value, int(action, 2), float(strength))

    def act(self, message: str) -> Optional[str]:
        """Run one cycle on ``message`` and return the winner's action (None: no rule matched)."""
        bits = int(check_bits(message, self.condition_bits), 2)
        p = self.params
        if self._pending is not None:
            self.counters['unrewarded'] += 1
            self._pending = None
        if p.learning and p.ga_period and not p.ga_niche and self.counters['cycles'] \
                and self.counters['cycles'] % p.ga_period == 0:
            self._ga()
        found = self._matching(bits)
        if p.covering and self._cover_missing(message, found):
            found = self._matching(bits)
        if p.learning and p.remove_known_wrong and self._remove_known_wrong(found):
            found = self._matching(bits)
        self.counters['cycles'] += 1
        n, matched = self._n, found.rules
        if matched.size == 0:
            self.counters['no_match'] += 1
            if p.learning and p.tax_life:
                self._strength[:n] -= p.tax_life * self._strength[:n]
            return None
        strength = self._strength[matched]
        bid = found.bid_factor(p) * strength
        effective = bid
        if p.learning and p.sigma_bid > 0:
            effective = bid + self._rng.normal(0.0, p.sigma_bid, matched.size)
        if p.prove_generality and found.general.size:
            effective = self._untested_lose(found, bits, effective)
        k = int(effective.argmax())
        same, winners, others, action, self._pending_targets = found.split(self, k, p.action_set)
        if p.learning:
            tax_life, tax_bid, pay_rate, _ = self._rates()
            if p.tax_life:
                store = self._strength[:n]
                store -= tax_life * store
            paid = self._strength[matched]
            paid -= tax_bid * strength
            paid[same] -= bid[same] if p.pay_specificity else pay_rate * strength[same]
            self._strength[matched] = paid
        self._pending, self._pending_bits = int(matched[k]), bits
        self._pending_set, self._pending_others = winners, others
        # What the winner was charged (the bucket brigade passes it on).
        self._last_bid = float(bid[k]) if p.pay_specificity \
            else p.c_bid * p.bid1 * float(strength[k])
        return action

    def reinforce(self, reward: float) -> None:
        """Pay ``reward`` (> 0 reward, < 0 punishment) to the winner of the last cycle."""
        if not _is_number(reward):
            raise ValueError(f'reward {reward!r}: expected a finite number')
        if self._pending is None:
            raise NoPendingActionError('reward refused: no action is waiting for a reward')
        p = self.params
        winners, others = self._pending_set, self._pending_others
        chosen, other, general, general_others = self._pending_targets \
            or self._targets(winners, others)
        # Nothing pending any more: the sets go too (a removal below would leave them pointing
        # past the store, and a store saved then would not load).
        self._pending, self._pending_set, self._pending_others = None, winners[:0], others[:0]
        self.counters['rewards' if reward > 0 else 'punishments'] += 1
        if not p.learning:
            return
        self._strength[chosen] += reward
        if reward > 0:
            if p.prove_generality:
                self._witness(winners, self._pending_bits)
            self._count(self._rewarded, winners, chosen)
            if p.others_punishment > 0 and others.size:
                _, _, pay_rate, punishment = self._rates()
                punished = self._strength[other]
                pay = self.bids(other) if p.pay_specificity else pay_rate * punished
                punished -= pay + punishment
                self._strength[other] = punished
                self._count(self._punished, others, other)
        elif reward < 0:
            self._count(self._punished, winners, chosen)
        doomed = []
        if p.punish_removes:
            doomed.append(winners[self._strength[winners] < p.strength_floor])
        if p.remove_punished_general:
            doomed.append(general if reward < 0 else general_others
                          if p.others_punishment > 0 and reward > 0 else winners[:0])
        if p.subsume_after and reward > 0 and general.size:  # only general rules are subsumed
            doomed.append(self._subsumed(winners))
        doomed = [d for d in doomed if d.size]
        doomed = winners[:0] if not doomed else doomed[0] if len(doomed) == 1 \
            and doomed[0].size == 1 else np.unique(np.concatenate(doomed))
        children = None
        if p.ga_niche and p.ga_period and self.counters['cycles'] % p.ga_period == 0:
            parents = winners[~np.isin(winners, doomed)] if doomed.size else winners
            if parents.size:
                children = self._breed(parents, self._pending_bits)
        self._remove(doomed)
        if children is not None:
            self._add_offspring(*children)

    def post(self, messages: Iterable[str], tag=None) -> None:
        """Queue messages on the message list (all or none), each with ``tag``."""
        self.messages.post(messages, tag)

    def step(self) -> Optional[Cycle]:
        """Serve the oldest message of the list (None when it is empty)."""
        item = self.messages.pop()
        return None if item is None else Cycle(item[0], self.act(item[0]), item[1])

    # --- save and load -----------------------------------------------------------------------

    _COLUMNS = {'care': np.uint64, 'value': np.uint64, 'action': np.uint64,
                'strength': np.float64, 'rewarded': np.int64, 'punished': np.int64}
    _EVIDENCE = {'home': np.uint64, 'varied': np.uint64}  # with prove_generality (``_witness``)

    def state(self) -> dict:
        """Return the whole state as plain data: rules, counters, pending winner, messages, RNG."""
        columns = self._columns(np.arange(self._n))  # without the specificity: it follows
        state = {**self._header(), 'rules': [list(row) for row in zip(*columns[:3], *columns[4:])]}
        if self.params.prove_generality:
            state['evidence'] = [self._home[:self._n].tolist(), self._varied[:self._n].tolist()]
        return state

    def save(self, path, extra: Optional[dict] = None, fsync: bool = True,
             keep_previous: bool = False, binary: bool = False) -> None:
        """
        Write the state (and ``extra``, e.g. a node's own) to ``path`` as JSON, atomically.

        ``binary``: an ``.npz`` archive of the store's arrays and the rest as JSON instead, whose
        cost is a copy of the arrays (a JSON store's is a text per rule). ``load`` reads both.
        ``keep_previous`` keeps the file it replaces beside it (``files.previous(path)``).
        """
        state = self._header() if binary else self.state()
        if extra is not None:
            state['extra'] = extra
        if binary:
            names = (*self._COLUMNS, *(self._EVIDENCE if self.params.prove_generality else ()))
            arrays = {name: getattr(self, '_' + name)[:self._n] for name in names}
            write_arrays(path, state, arrays, fsync=fsync, keep_previous=keep_previous)
        else:
            write_json(path, state, fsync=fsync, keep_previous=keep_previous)  # compact: fast

    def load(self, path) -> Optional[dict]:
        """
        Replace the store, counters and RNG with those saved in ``path`` (params stay).

        A file that is unreadable, corrupt, truncated or for other bit lengths raises
        ``ValueError`` and leaves this system exactly as it was. Returns the file's ``extra``.
        """
        data, columns = self._read_file(path)
        try:
            self.set_state(data, columns)
        except ValueError as e:
            raise ValueError(f'{path}: {e}') from None
        return data.get('extra')

    def _read_rules(self, rules, evidence=None) -> dict:
        """Return the store's columns (care, ..., punished; home and varied with ``evidence``)."""
        care, value, action, strength, record = [], [], [], [], []
        for i, rule in enumerate(rules):
            _need(isinstance(rule, list) and len(rule) in (3, 5),
                  f'rule {i} is not [cond, action, S] or [cond, action, S, rewarded, punished]')
            try:
                check_bits(rule[0], self.condition_bits, _TERNARY, 'condition')
                check_bits(rule[1], self.action_bits, what='action')
            except ValueError as e:
                raise ValueError(f'invalid rule store: rule {i}: {e}') from None
            _need(_is_number(rule[2]), f'rule {i}: strength {rule[2]!r}')
            counts = rule[3:] or [0, 0]
            _need(all(isinstance(c, int) and not isinstance(c, bool) and c >= 0 for c in counts),
                  f'rule {i}: rewarded / punished counts {counts!r}')
            record.append(counts)
            c, v = self._encode_condition(rule[0])
            care.append(c)
            value.append(v)
            action.append(int(rule[1], 2))
            strength.append(float(rule[2]))
        rewarded, punished = np.array(record, dtype=np.int64).reshape(-1, 2).T
        _need(evidence is None or isinstance(evidence, list) and len(evidence) == 2, 'evidence')
        return {'care': care, 'value': value, 'action': action, 'strength': strength,
                'rewarded': rewarded, 'punished': punished,
                **dict(zip(self._EVIDENCE, evidence or ()))}

    def set_state(self, data: dict, columns: Optional[dict] = None) -> None:
        """
        Restore a ``state()``; validate all of it first, so a bad one changes nothing.

        ``columns``: the store's arrays of a binary file (``data`` then has no ``rules``).
        """
        _need(isinstance(data, dict) and data.get('format') == FORMAT, f'format is not {FORMAT}')
        for key in ('condition_bits', 'action_bits'):
            _need(data.get(key) == getattr(self, key),
                  f'{key} is {data.get(key)!r}, this system has {getattr(self, key)}')
        if columns is None:
            rules = data.get('rules')
            _need(isinstance(rules, list), 'rules missing')
            _need(len(rules) <= self.params.max_size,
                  f'{len(rules)} rules exceed max_size {self.params.max_size}')
            columns = self._read_rules(rules, data.get('evidence'))
        columns = self._checked_columns(columns)
        n = len(columns['strength'])
        counters = data.get('counters')
        _need(isinstance(counters, dict) and set(counters) == set(COUNTERS)
              and all(isinstance(v, int) and not isinstance(v, bool) and v >= 0
                      for v in counters.values()), 'counters')
        pending = data.get('pending')
        _need(pending is None or (isinstance(pending, int) and not isinstance(pending, bool)
                                  and 0 <= pending < n),
              'pending')
        sets = []
        for key, default in (('pending_set', [] if pending is None else [pending]),
                             ('pending_others', [])):
            # With nothing pending the sets mean nothing (files of earlier versions kept them
            # after the reward, pointing past the store once rules were removed): not read.
            members = data.get(key, default) if pending is not None else []
            _need(isinstance(members, list) and all(
                 isinstance(j, int) and not isinstance(j, bool) and 0 <= j < n
                 for j in members), key)
            sets.append(np.array(members, dtype=np.int64))
        bits = data.get('pending_message')
        try:
            bits = 0 if bits is None else int(check_bits(bits, self.condition_bits), 2)
        except (TypeError, ValueError):
            _need(False, 'pending_message')
        messages = MessageList(self.params.message_list_size, self.condition_bits)
        try:
            for message, tag in data.get('messages', []):
                messages.post([message], tag)
            rng = np.random.default_rng()
            rng.bit_generator.state = data['rng']
        except (KeyError, TypeError, ValueError, OverflowError) as e:
            raise ValueError(f'invalid rule store: messages or rng: {e}') from None
        # Everything is valid: swap it in.
        self._allocate(self.params.max_size)
        for name, column in columns.items():
            getattr(self, '_' + name)[:n] = column
        self._spec[:n] = _popcount(self._care[:n])
        self._n = n
        self.counters = dict(counters)
        self._pending, self._pending_bits = pending, bits
        self._pending_set, self._pending_others = sets
        self.messages = messages
        self._rng = rng

    @classmethod
    def from_file(cls, path, params: Optional[Params] = None) -> 'ClassifierSystem':
        """Build a system from a saved file, with the file's params unless ``params`` is given."""
        data, _ = cls._read_file(path)
        try:
            bits = int(data['condition_bits']), int(data['action_bits'])
            if params is None:
                params = Params.from_dict(data['params'])
        except (ValueError, KeyError, TypeError) as e:
            raise ValueError(f'{path}: cannot read a rule store: {e}') from None
        system = cls(*bits, params.__class__(**{**params.to_dict(), 'initial_size': 0}))
        system.params = params
        system.load(path)
        return system

    def _header(self) -> dict:
        """Return the state less its rules: bits, params, counters, pending, messages, RNG."""
        return {
            'format': FORMAT,
            'condition_bits': self.condition_bits,
            'action_bits': self.action_bits,
            'params': self.params.to_dict(),
            'counters': dict(self.counters),
            'pending': self._pending,
            'pending_set': self._pending_set.tolist() if self._pending is not None else [],
            'pending_others': self._pending_others.tolist() if self._pending is not None else [],
            'pending_message': (format(self._pending_bits, f'0{self.condition_bits}b')
                                if self._pending is not None else None),
            'messages': [list(item) for item in self.messages],
            'rng': self._rng.bit_generator.state,
        }

    @staticmethod
    def _read_file(path) -> tuple:
        """Return a saved file's data and, if it is binary, its columns; else ``ValueError``."""
        try:
            return read_data(path)
        except (OSError, ValueError) as e:
            raise ValueError(f'{path}: cannot read a rule store: {e}') from None

    def _checked_columns(self, columns: dict) -> dict:
        """Return the store's columns as arrays if they make a valid store; else ``ValueError``."""
        kinds = {**self._COLUMNS, **self._EVIDENCE}
        _need(isinstance(columns, dict) and set(columns) in (set(self._COLUMNS), set(kinds)),
              'columns')
        try:
            columns = {name: np.asarray(columns[name], kinds[name]) for name in columns}
        except (TypeError, ValueError, OverflowError):
            _need(False, 'columns')
        n = columns['strength'].size
        if 'home' not in columns:  # no evidence kept: every rule may win where it matches
            columns.update(home=np.zeros(n, np.uint64), varied=np.full(n, _UNKNOWN))
        _need(all(c.shape == (n,) for c in columns.values()), 'columns of unequal lengths')
        _need(n <= self.params.max_size, f'{n} rules exceed max_size {self.params.max_size}')
        outside = ~np.uint64((1 << self.condition_bits) - 1)
        _need(not (columns['care'] & outside).any(), 'conditions longer than condition_bits')
        _need(not (columns['action'] & ~np.uint64((1 << self.action_bits) - 1)).any(),
              'actions longer than action_bits')
        _need(np.isfinite(columns['strength']).all(), 'strengths not finite')
        _need((columns['rewarded'] >= 0).all() and (columns['punished'] >= 0).all(),
              'negative rewarded / punished counts')
        columns['value'] &= columns['care']  # a '#' position has no value (as in a JSON store)
        return columns

    # --- internals ---------------------------------------------------------------------------

    def _allocate(self, capacity: int) -> None:
        self._care = np.zeros(capacity, np.uint64)
        self._value = np.zeros(capacity, np.uint64)
        self._action = np.zeros(capacity, np.uint64)
        self._strength = np.zeros(capacity, np.float64)
        self._spec = np.zeros(capacity, np.int64)
        self._rewarded = np.zeros(capacity, np.int64)
        self._punished = np.zeros(capacity, np.int64)
        self._offspring = np.zeros(capacity, bool)  # made by the GA (not saved: loaded = False)
        # With prove_generality: the message of a rule's first reward, and the positions where
        # its later rewarded messages differ from it (_UNKNOWN: not watched, the rule is free).
        self._home = np.zeros(capacity, np.uint64)
        self._varied = np.zeros(capacity, np.uint64)
        self._pending_set = np.zeros(0, np.int64)
        self._pending_others = np.zeros(0, np.int64)
        self._n = 0
        self._matches = {}
        self._changes = 0  # counts the changes of the store (``_forget``)
        self._pending_targets = None  # what the pending reward changes (``_targets``)
        self._rates_of = (None,)  # the params and their ``_rates``

    def _rules(self, indices: np.ndarray) -> list:
        """Return the rules at ``indices``."""
        return [Rule(*row) for row in zip(*self._columns(indices))]

    def _columns(self, indices: np.ndarray) -> tuple:
        """Return the rules at ``indices`` as columns: conditions, actions, then numbers."""
        c, width = self.condition_bits, self.condition_bits + self.action_bits
        text = _SYMBOLS[self._decode(indices)].tobytes().decode('ascii')
        rows = [text[j:j + width] for j in range(0, len(text), width)]
        return ([row[:c] for row in rows], [row[c:] for row in rows],
                self._strength[indices].tolist(), self._spec[indices].tolist(),
                self._rewarded[indices].tolist(), self._punished[indices].tolist())

    def _action_string(self, action) -> str:
        return format(int(action), f'0{self.action_bits}b')

    def _encode_condition(self, condition: str):
        care = int(''.join('0' if c == '#' else '1' for c in condition), 2)
        return care, int(condition.replace('#', '0'), 2)

    def _encode(self, symbols: np.ndarray):
        """Symbol rows (condition 0/1/2=#, then action 0/1) -> care, value, action arrays."""
        cond = symbols[:, :self.condition_bits].astype(np.uint64)
        act = symbols[:, self.condition_bits:].astype(np.uint64)
        care = np.bitwise_or.reduce((cond != 2).astype(np.uint64) << self._cshift, axis=1)
        value = np.bitwise_or.reduce((cond == 1).astype(np.uint64) << self._cshift, axis=1)
        action = np.bitwise_or.reduce(act << self._ashift, axis=1)
        return care, value, action

    def _decode(self, indices) -> np.ndarray:
        """Rules at ``indices`` -> symbol rows (condition 0/1/2=#, then action 0/1)."""
        one = np.uint64(1)
        care = (self._care[indices, None] >> self._cshift) & one
        value = (self._value[indices, None] >> self._cshift) & one
        action = (self._action[indices, None] >> self._ashift) & one
        return np.hstack([np.where(care == 1, value, 2), action]).astype(np.uint8)

    def _random_symbols(self, count: int) -> np.ndarray:
        cond = self._rng.integers(0, 2, (count, self.condition_bits), dtype=np.uint8)
        cond[self._rng.random((count, self.condition_bits)) < self.params.p_hash] = 2
        act = self._rng.integers(0, 2, (count, self.action_bits), dtype=np.uint8)
        return np.hstack([cond, act])

    def _add_random(self, count: int) -> None:
        if count:
            care, value, action = self._encode(self._random_symbols(count))
            self._append(care, value, action, np.full(count, self.params.initial_strength))

    def _append(self, care, value, action, strength) -> None:
        n, k = self._n, len(care)
        self._care[n:n + k] = care
        self._value[n:n + k] = value
        self._action[n:n + k] = action
        self._strength[n:n + k] = strength
        self._spec[n:n + k] = _popcount(np.asarray(care, dtype=np.uint64))
        self._rewarded[n:n + k] = 0
        self._punished[n:n + k] = 0
        self._offspring[n:n + k] = False
        self._home[n:n + k] = 0
        self._varied[n:n + k] = _UNKNOWN
        self._n = n + k
        self._forget(care, value)

    def _put(self, i, care, value, action, strength) -> None:
        self._forget(np.append(self._care[i], care), np.append(self._value[i], value))
        self._care[i] = care
        self._value[i] = value
        self._action[i] = action
        self._strength[i] = strength
        self._spec[i] = _popcount(np.asarray(care, dtype=np.uint64))
        self._rewarded[i] = 0
        self._punished[i] = 0
        self._offspring[i] = False
        self._home[i] = 0
        self._varied[i] = _UNKNOWN

    def _insert(self, care, value, action, strength) -> int:
        if self._n < len(self._care):
            self._append([care], [value], [action], [strength])
            return self._n - 1
        key = self._replace_key(self._n)
        i = int(np.argmin(key if np.isfinite(key).any() else self._strength[:self._n]))
        self._put([i], [care], [value], [action], [strength])
        self.counters['removed'] += 1
        return i

    def _remove(self, doomed) -> None:
        """
        Remove the rules ``doomed`` (distinct indices): the last rules take their places.

        The store ends as when each is removed in turn, the highest first, and the rule then last
        takes its place; but each array moves once.
        """
        doomed = np.asarray(doomed, np.intp)
        if not doomed.size:
            return
        held, last = {}, self._n  # a place -> the rule there now, where one moved in
        for i in sorted(doomed.tolist(), reverse=True):
            last -= 1
            held[i] = held.get(last, last)
        holes = [i for i in held if i < last]
        movers = [held[i] for i in holes]
        changed = np.concatenate([doomed, np.array(movers, np.intp)])
        self._forget(self._care[changed], self._value[changed])
        for array in self._arrays():
            array[holes] = array[movers]
        self.counters['removed'] += self._n - last
        self._n = last

    def _arrays(self):
        return (self._care, self._value, self._action, self._strength, self._spec,
                self._rewarded, self._punished, self._offspring, self._home, self._varied)

    def _replace_key(self, n: int) -> np.ndarray:
        """Strength of the first ``n`` rules for replacement; spared rules are inf."""
        key = self._strength[:n].copy()
        if self.params.protect_experienced:
            tried = (self._rewarded[:n] > 0) | (self._punished[:n] > 0)
            spared = tried & ((self._punished[:n] == 0)
                              | (self._spec[:n] == self.condition_bits))
            key[spared] = np.inf
        return key

    def _forget(self, care=None, value=None) -> None:
        """
        Drop the kept match sets of the messages that the rules ``care``, ``value`` match.

        Called for the rules that come, go or move in the store (None: every set goes); the
        other sets stay as they are. Many sets or rules: every set goes.
        """
        self._changes += 1
        self._pending_targets = None  # its general rules may be others now
        if care is None or len(care) > _FORGET_ONE_BY_ONE \
                or len(self._matches) > _FORGET_ONE_BY_ONE:
            self._matches = {}
        elif self._matches:
            kept = np.fromiter(self._matches, np.uint64, len(self._matches))
            care, value = np.asarray(care, np.uint64), np.asarray(value, np.uint64)
            hit = ((((kept[:, None] ^ value) & care) == 0).any(axis=1))
            for bits in kept[hit].tolist():
                del self._matches[bits]

    def _matching(self, bits: int) -> _Match:
        """Return the rules that match the message ``bits`` (kept until they change)."""
        found = self._matches.get(bits)
        if found is None:
            if len(self._matches) >= _MATCHES_KEPT:
                self._matches.clear()
            found = self._matches[bits] = _Match(self, bits)
        return found

    def _count(self, counts: np.ndarray, rules: np.ndarray, select) -> None:
        """Add one to ``counts`` of ``rules`` (``select``: ``_selector(rules)``)."""
        after = counts[select] + _ONE
        counts[select] = after
        if select is rules:
            if 1 not in after.tolist():  # a few rules: quicker than a numpy reduction
                return
            rules = rules[after == 1]
        elif after != 1:
            return
        # A specific rule matches one message (its value): the check there is out of date.
        for bits in self._value[rules[self._spec[rules] == self.condition_bits]].tolist():
            found = self._matches.get(bits)
            if found is not None:
                found.checked = False

    def _targets(self, winners: np.ndarray, others: np.ndarray) -> tuple:
        """Return what a reward changes: winners, others (``_selector``), the general of each."""
        c = self.condition_bits
        return (_selector(winners), _selector(others), winners[self._spec[winners] < c],
                others[self._spec[others] < c])

    def _rates(self) -> tuple:
        """
        Return ``tax_life``, ``tax_bid``, ``c_bid * bid1`` and ``others_punishment``.

        As 0-d arrays: numpy multiplies an array by these quicker than by Python floats.
        """
        if self._rates_of[0] is not self.params:
            p = self.params
            self._rates_of = (p, *(np.array(v) for v in (
                p.tax_life, p.tax_bid, p.c_bid * p.bid1, p.others_punishment)))
        return self._rates_of[1:]

    def _untested_lose(self, found: _Match, bits: int, effective: np.ndarray) -> np.ndarray:
        """
        Return the effective bids with those of the untested general rules at -inf.

        Untested: rewarded, but on one message only, and that is not ``bits`` (``_witness``).
        When every matching rule is untested, the bids stay as they are.
        """
        general = found.general
        untested = (self._varied[general] == 0) & (self._home[general] != np.uint64(bits)) \
            & (self._rewarded[general] > 0)
        if not untested.any() or untested.all() and general.size == found.rules.size:
            return effective
        effective = np.array(effective, dtype=float)
        effective[np.flatnonzero(found.specificity < self.condition_bits)[untested]] = -np.inf
        return effective

    def _witness(self, winners: np.ndarray, bits: int) -> None:
        """Note a reward on ``bits``: a rule's first is its home, the others where it varies."""
        home, varied = self._home, self._varied
        for i, rewarded in zip(winners.tolist(), self._rewarded[winners].tolist()):
            if rewarded:
                varied[i] = int(varied[i]) | (int(home[i]) ^ bits)
            else:
                home[i], varied[i] = bits, 0

    def _shown_wrong(self, care: int, value: int, action: int) -> bool:
        """Whether the specific rules a condition matches show ``action`` wrong on a message."""
        n = self._n
        mine = np.flatnonzero((self._spec[:n] == self.condition_bits)
                              & (((self._value[:n] ^ np.uint64(value)) & np.uint64(care)) == 0))
        if not mine.size:
            return False
        same = self._action[mine] == action
        rewarded, punished = self._rewarded[mine] > 0, self._punished[mine] > 0
        return bool((same & punished & ~rewarded).any() or (~same & rewarded & ~punished).any())

    def _remove_known_wrong(self, found: _Match) -> int:
        """Remove the general matching rules whose action the specific ones show wrong."""
        rules, general = found.specific, found.general
        if rules.size == 0 or general.size == 0 or found.checked:
            return 0
        # A few rules: plain Python is quicker than numpy here.
        wrong, right = set(), set()  # actions punished and never rewarded; the other way round
        for a, rewarded, punished in zip(self._action[rules].tolist(),
                                         self._rewarded[rules].tolist(),
                                         self._punished[rules].tolist()):
            if rewarded and not punished:
                right.add(a)
            elif punished and not rewarded:
                wrong.add(a)
        doomed = [i for i, a in zip(general.tolist(), self._action[general].tolist())
                  if a in wrong or (right and a not in right)] if wrong or right else []
        if not doomed:
            found.checked = True  # nothing to remove until a specific rule here is first tried
        self._remove(doomed)
        return len(doomed)

    def _cover_missing(self, message: str, found: _Match) -> int:
        """Covering: return how many rules were made for ``message`` (``cover_all_actions``)."""
        if not (self.params.cover_all_actions and self.action_bits <= 8):
            if found.rules.size:
                return 0
            self._cover(int(message, 2))
            return 1
        if found.full == self._changes:
            return 0
        actions = 1 << self.action_bits
        if self.params.cover_p_hash > 0:  # general covering: what any matching rule advocates
            have = set(found.actions.tolist())
            proven = ((self._rewarded[found.rules] > 0) & (self._punished[found.rules] == 0)).any()
        else:  # specific covering: the message's own record
            have, proven = set(self._action[found.specific].tolist()), False
        if len(have) == actions or proven:
            found.full = self._changes
            return 0
        missing = np.array([a for a in range(actions) if a not in have], dtype=np.intp)
        self._cover(int(message, 2), self._rng.permutation(missing))
        return missing.size

    def _cover(self, bits: int, actions: Optional[np.ndarray] = None) -> None:
        """Cover ``bits`` with a rule for each of ``actions`` in turn (None: a random one)."""
        p, k = self.params, 1 if actions is None else len(actions)
        strength = p.initial_strength
        hashes = (self._rng.random((k, self.condition_bits)) < p.cover_p_hash).astype(np.uint64)
        care = np.bitwise_or.reduce((1 - hashes) << self._cshift, axis=1)
        if actions is None:  # its bits drawn after the condition's
            drawn = self._rng.integers(0, 2, self.action_bits).astype(np.uint64)
            actions = np.bitwise_or.reduce(drawn << self._ashift, keepdims=True)
        value, action = np.uint64(bits) & care, actions.astype(np.uint64)
        self.counters['covered'] += k
        room = min(len(self._care) - self._n, k)
        if room:
            self._append(care[:room], value[:room], action[:room], np.full(room, strength))
        key = self._replace_key(self._n) if room < k else None
        for j in range(room, k):  # a full store: each replaces the weakest of that moment
            i = int(np.argmin(key if np.isfinite(key).any() else self._strength[:self._n]))
            self._put([i], care[j:j + 1], value[j:j + 1], action[j:j + 1], [strength])
            key[i] = strength  # a new rule is spared by nothing
            self.counters['removed'] += 1

    def _ga(self) -> None:
        """One generation: select, cross, mutate; add offspring, replace, remove the weak."""
        p, n = self.params, self._n
        count = int(round(p.ga_fraction * n / 2)) * 2
        if n < 2 or count < 2:
            return
        self.counters['ga_runs'] += 1
        fitness = np.maximum(self._strength[:n], 0.0)
        total = fitness.sum()
        parents = self._rng.choice(n, size=count, p=fitness / total if total > 0 else None)
        children = self._decode(parents)
        length = children.shape[1]
        for i in range(0, count, 2):
            if length > 1 and self._rng.random() < p.p_crossover:
                cut = int(self._rng.integers(1, length))
                tail = children[i, cut:].copy()
                children[i, cut:] = children[i + 1, cut:]
                children[i + 1, cut:] = tail
        mutate = self._rng.random(children.shape) < p.p_mutation
        cond = children[:, :self.condition_bits]
        shift = self._rng.integers(1, 3, cond.shape, dtype=np.uint8)
        cmask = mutate[:, :self.condition_bits]
        cond[cmask] = (cond[cmask] + shift[cmask]) % 3
        amask = mutate[:, self.condition_bits:]
        children[:, self.condition_bits:][amask] ^= 1
        parent_strength = np.minimum(
            self._strength[parents].reshape(-1, 2).mean(axis=1).repeat(2),
            p.initial_strength) * p.offspring_strength
        self._add_offspring(*self._encode(children), parent_strength)
        keep = self._strength[:self._n] >= p.strength_floor
        if p.punish_removes and not keep.all():
            n = int(keep.sum())
            for array in self._arrays():
                array[:n] = array[:self._n][keep]
            self.counters['removed'] += self._n - n
            self._n = n
            self._forget()

    def _breed(self, members: np.ndarray, bits: int):
        """Return two offspring of the action set ``members`` (message ``bits``), or None."""
        p, c, rng = self.params, self.condition_bits, self._rng
        self.counters['ga_runs'] += 1
        # A few rules: plain Python is quicker than numpy here (the same sums, in the same order).
        strengths = self._strength[members].tolist()
        wheel = list(itertools.accumulate(max(x, 0.0) for x in strengths))
        if wheel[-1] > 0:
            picks = [min(bisect.bisect_right(wheel, r * wheel[-1]), len(wheel) - 1)
                     for r in rng.random(2).tolist()]
        else:
            picks = rng.integers(0, members.size, 2).tolist()
        parents = [int(members[k]) for k in picks]
        care = [int(self._care[i]) for i in parents]
        value = [int(self._value[i]) for i in parents]
        if c > 1 and rng.random() < p.p_crossover:
            tail = (1 << (c - int(rng.integers(1, c)))) - 1  # the positions after the cut
            care = [(care[0] & ~tail) | (care[1] & tail), (care[1] & ~tail) | (care[0] & tail)]
            value = [(value[0] & ~tail) | (value[1] & tail),
                     (value[1] & ~tail) | (value[0] & tail)]
        # Mutation: a position becomes # or, if it was #, the message's bit (so both match it).
        flips = [sum(1 << (c - 1 - j) for j, hit in enumerate(row) if hit)
                 for row in (rng.random((2, c)) < p.p_mutation).tolist()]
        strength = min((strengths[picks[0]] + strengths[picks[1]]) / 2,
                       p.initial_strength) * p.offspring_strength
        proven = [(int(self._care[i]), int(self._value[i])) for i in parents if p.subsume_after
                  and self._punished[i] == 0 and self._rewarded[i] >= p.subsume_after]
        kept = []
        action = self._action[parents[0]]
        for k, m in enumerate(flips):
            ck = care[k] ^ m
            vk = (value[k] & ~m) | (bits & m & ck)
            if any(_covers(pc, pv, ck, vk) for pc, pv in proven):
                continue  # subsumed by a proven parent
            if p.ga_drop_known_wrong and ck != (1 << c) - 1 and self._shown_wrong(ck, vk, action):
                continue
            kept.append((ck, vk))
        if not kept:
            return None
        care, value = (np.array(column, np.uint64) for column in zip(*kept))
        return care, value, np.full(len(kept), action, np.uint64), np.full(len(kept), strength)

    def _subsumed(self, members: np.ndarray) -> np.ndarray:
        """Return the general rules of ``members`` its most general proven rule covers."""
        after, c = self.params.subsume_after, self.condition_bits
        spec, rewarded = self._spec[members].tolist(), self._rewarded[members].tolist()
        punished = self._punished[members].tolist()
        proven = [(spec[j], j) for j in range(len(spec)) if rewarded[j] >= after
                  and not punished[j]]
        if not proven:
            return members[:0]
        best = min(proven)[1]  # the most general, the first of them
        care, value = self._care[members].tolist(), self._value[members].tolist()
        return members[[j for j in range(len(spec)) if j != best and spec[j] < c
                        and _covers(care[best], value[best], care[j], value[j])]]

    def _add_offspring(self, care, value, action, strength) -> None:
        """Add offspring while the store has room, then replace (``replacement``)."""
        p, n, count = self.params, self._n, len(care)
        if p.ga_drop_copies:
            # A child is fresh when neither the store nor an earlier child holds its rule.
            held = ((self._care[:n, None] == care) & (self._value[:n, None] == value)
                    & (self._action[:n, None] == action)).any(axis=0).tolist()
            rules = list(zip(care.tolist(), value.tolist(), action.tolist()))
            fresh = np.array([not held[j] and rule not in rules[:j]
                              for j, rule in enumerate(rules)], bool)
            care, value, action = care[fresh], value[fresh], action[fresh]
            strength = strength[fresh]
            count = int(fresh.sum())
        room = min(len(self._care) - n, count)
        self._append(care[:room], value[:room], action[:room], strength[:room])
        self._offspring[n:n + room] = True
        if room < count:
            rest = slice(room, count)
            victims = self._victims(care[rest], value[rest], n)  # old rules only
            victims, first = np.unique(victims, return_index=True)
            chosen = np.arange(room, count)[first]
            spared = ~np.isfinite(self._replace_key(n)[victims])
            victims, chosen = victims[~spared], chosen[~spared]
            self._put(victims, care[chosen], value[chosen], action[chosen], strength[chosen])
            self._offspring[victims] = True
            self.counters['removed'] += len(victims)
            count = room + len(victims)
        self.counters['offspring'] += count

    def _victims(self, care, value, n: int) -> np.ndarray:
        """Choose one of the first ``n`` rules to replace for each child (crowding or weakest)."""
        p, k = self.params, len(care)
        strength = self._replace_key(n)
        if p.replacement == 'weakest':
            return np.argpartition(strength, k - 1)[:k] if k < n else np.arange(n)
        pools = self._rng.integers(0, n, (k, p.crowding_factor, p.crowding_subpop))
        weakest = strength[pools].argmin(axis=2)[..., None]
        candidates = np.take_along_axis(pools, weakest, 2)[..., 0]
        c_care, c_value = self._care[candidates], self._value[candidates]
        care, value = care[:, None], value[:, None]
        differ = (c_care ^ care) | ((c_value ^ value) & c_care & care)
        best = _popcount(differ.ravel()).reshape(differ.shape).argmin(axis=1)
        return candidates[np.arange(k), best]
