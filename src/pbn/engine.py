"""Which simulator runs a config: the compiled chain (`pbn_fast`, numba) where it is exact, else
the Python loop (`pbn.loop.run`). Both return the same `pbn.loop.RunResult` (pbn_fast is tested
bit-for-bit against the loop on the configs its `supports()` accepts).

Engines (`pbn simulate --engine`, `pbn sweep --engine`):
  auto    the compiled chain when pbn_fast.supports(cfg), else the Python loop (the default);
  fast    the compiled chain, or an error naming what it does not cover;
  python  always the Python loop (the per-run reference path).
"""

from __future__ import annotations

import importlib
from types import ModuleType

from pbn_interfaces_py.errors import ConfigError

ENGINES = ("auto", "fast", "python")


def fast_module() -> tuple[ModuleType | None, str]:
    """(pbn_fast, "") or (None, why it cannot be imported)."""
    try:
        return importlib.import_module("pbn_fast"), ""
    except Exception as exc:  # noqa: BLE001 - e.g. numba missing or broken: the Python loop runs
        return None, f"pbn_fast cannot be imported ({type(exc).__name__}: {exc})"


def check_engine(engine: str, key: str = "--engine") -> str:
    if engine not in ENGINES:
        raise ConfigError(key, engine, "one of " + ", ".join(ENGINES))
    return engine


def choose(cfg, engine: str = "auto", key: str = "--engine") -> tuple[ModuleType | None, str]:
    """(pbn_fast if it runs cfg else None, why not: "" when it does, or the reason; for engine
    "python" the reason is the choice). Engine "fast" on a config it does not cover raises
    ConfigError with the reason."""
    check_engine(engine, key)
    if engine == "python":
        return None, f"{key} python"
    mod, why = fast_module()
    if mod is not None:
        ok, why = mod.supports(cfg)
        if ok:
            return mod, ""
    if engine == "fast":
        raise ConfigError(key, "fast", f"a config the compiled chain covers; it does not cover "
                          f"{reason_text(why)}; --engine auto runs it in the Python loop")
    return None, why


def reason_text(why: str) -> str:
    """supports()'s reason as a clause: `estimator.enabled = True (the kernel implements False)`."""
    head, sep, rest = why.partition(": ")
    return f"{head} ({rest})" if sep else why


def describe(why: str) -> str:
    """The one line `pbn simulate` prints: which path runs, and why not the compiled chain."""
    if not why:
        return "simulating with the compiled chain"
    if why.startswith("--engine"):
        return f"{why}: running the Python loop"
    if why.startswith("pbn_fast cannot"):
        return f"{why}: running the Python loop"
    return f"compiled chain does not cover {reason_text(why)}: running the Python loop"


class Redone:
    """Collects pbn_fast's notes of runs the kernel left early (a gate rejection, the pitch
    limit, a blocked allocation) and that pbn.loop.run ran again: `with Redone() as r: ...`,
    then r.notes."""

    def __init__(self):
        import logging

        self.notes: list[str] = []
        outer = self

        class _H(logging.Handler):
            def emit(self, record):
                outer.notes.append(record.getMessage())

        self._log = logging.getLogger("pbn_fast")
        self._h = _H(logging.INFO)

    def __enter__(self) -> Redone:
        import logging

        self._level, self._propagate = self._log.level, self._log.propagate
        if self._log.getEffectiveLevel() > logging.INFO:  # (then only here: not passed on to the root's handlers)
            self._log.setLevel(logging.INFO)
            self._log.propagate = False
        self._log.addHandler(self._h)
        return self

    def __exit__(self, *exc) -> None:
        self._log.removeHandler(self._h)
        self._log.setLevel(self._level)
        self._log.propagate = self._propagate
