"""The contract shared by every pbn package: errors, config validation, units.

Nothing here imports rclpy, so the numerical cores can depend on it.
"""

from .errors import ConfigError, PathError, PbnError, SolverError, StateError

__all__ = ["ConfigError", "PathError", "PbnError", "SolverError", "StateError"]
