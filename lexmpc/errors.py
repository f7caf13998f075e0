"""The library's own exceptions: one base class, messages that name the field and what is allowed."""


class LexMPCError(Exception):
    """Base class of every error lexmpc raises on purpose."""


class SpecError(LexMPCError, ValueError):
    """Bad input: a field of a task, hierarchy, state, set-point or parameter is invalid.

    Raised before any solver runs. ``field`` names the offending field.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(f"{field}: {message}")


class UnknownNameError(SpecError):
    """A name (problem, controller, solver, task, parameter) that is not one of the valid ones."""

    def __init__(self, field: str, name: str, valid):
        self.name = name
        self.valid = sorted(valid)
        super().__init__(field, f"unknown {name!r}; valid choices: {', '.join(self.valid) or '(none)'}")


class SolverError(LexMPCError, RuntimeError):
    """A solver failed, hit its iteration limit or returned non-finite values."""
