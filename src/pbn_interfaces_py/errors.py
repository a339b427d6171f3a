"""Exception hierarchy. Every message says what was wrong and how to fix it."""


class PbnError(Exception):
    """Base class of every error raised by pbn."""


class ConfigError(PbnError, ValueError):
    """Invalid configuration: the message names the key, the value and what is allowed."""

    def __init__(self, key: str, value: object, allowed: str):
        self.key, self.value, self.allowed = key, value, allowed
        super().__init__(f"config key '{key}': got {value!r}; allowed: {allowed}")


class PathError(PbnError, ValueError):
    """A reference path the needle cannot follow (too curved, too short, malformed)."""


class SolverError(PbnError, RuntimeError):
    """The QP backend failed on a problem that should be solvable."""


class StateError(PbnError, RuntimeError):
    """A state left the domain of the model (e.g. pitch at +-90 deg, NaN pose)."""
