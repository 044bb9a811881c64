"""The error of a parameter (it names the bad value's parameter as a field), and its range."""

import dataclasses
from typing import NamedTuple, Optional


class ParameterError(ValueError):
    """The value of the parameter ``name`` is invalid: ``parameter <name>: <problem>``."""

    def __init__(self, name: str, problem: str):
        super().__init__(name, problem)  # the arguments again: it pickles (a sweep's workers)
        self.name, self.problem = name, problem

    def __str__(self) -> str:
        return f'parameter {self.name}: {self.problem}'


class Range(NamedTuple):
    """
    The values a numeric field takes: ``lo`` to ``hi``, each end closed unless said open.

    ``None``: unbounded on that side. A field's range is ``metadata={'range': Range(...)}``;
    ``check_ranges`` checks it and the nodes declare it in the parameter's descriptor.
    """

    lo: Optional[float] = None
    hi: Optional[float] = None
    open_lo: bool = False
    open_hi: bool = False

    def holds(self, value) -> bool:
        """Whether ``value`` is in the range."""
        return (self.lo is None or value > self.lo or (value == self.lo and not self.open_lo)) \
            and (self.hi is None or value < self.hi or (value == self.hi and not self.open_hi))

    def __str__(self) -> str:
        lo = '(-inf' if self.lo is None else ('(' if self.open_lo else '[') + f'{self.lo:g}'
        hi = 'inf)' if self.hi is None else f'{self.hi:g}' + (')' if self.open_hi else ']')
        return f'{lo}, {hi}'


def check_ranges(group) -> None:
    """Raise ``ParameterError`` for the first field of the dataclass ``group`` out of its range."""
    for f in dataclasses.fields(group):
        bounds, value = f.metadata.get('range'), getattr(group, f.name)
        if bounds is not None and not bounds.holds(value):
            raise ParameterError(f.name, f'value {value!r} is out of range {bounds}')
