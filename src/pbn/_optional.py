"""Optional dependencies (the extras of pyproject.toml): import them where they are needed, with an
error that names the fix when they are not installed."""

from __future__ import annotations

import importlib
from types import ModuleType

from pbn_interfaces_py.errors import PbnError


class MissingExtraError(PbnError, ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""


def require(module: str, extra: str, purpose: str = "") -> ModuleType:
    """Import `module` (e.g. "dask.distributed"), or raise MissingExtraError naming
    `pip install 'pbn[<extra>]'`. `purpose` says what needs it, e.g. "pbn sweep on worker processes"."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(f"{purpose or module} needs {module}, which is not installed ({exc}); "
                                f"install it with: pip install 'pbn[{extra}]'") from exc
