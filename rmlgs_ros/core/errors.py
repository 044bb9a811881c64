"""The error of a parameter: the one that names the bad value's parameter as a field."""


class ParameterError(ValueError):
    """The value of the parameter ``name`` is invalid: ``parameter <name>: <problem>``."""

    def __init__(self, name: str, problem: str):
        super().__init__(name, problem)  # the arguments again: it pickles (a sweep's workers)
        self.name, self.problem = name, problem

    def __str__(self) -> str:
        return f'parameter {self.name}: {self.problem}'
