"""The contract shared by every pbn package: errors, config validation (`schema`), units, the
needle (`NeedleParams`, the EFM, segment geometry), rotations, topic names and roles, stamp
pairing and the `step` parameters of the nodes.

Nothing here imports rclpy or another pbn package, so every layer can depend on it.
"""

from .errors import ConfigError, PathError, PbnError, SolverError, StateError

__all__ = ["ConfigError", "PathError", "PbnError", "SolverError", "StateError"]
