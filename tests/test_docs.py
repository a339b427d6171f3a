"""Docs that hold numbers are generated: they must be what the code gives now."""

from __future__ import annotations

import importlib.util
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _tool(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "tools" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_config_reference_is_what_the_dataclasses_and_shipped_configs_give():
    gen = _tool("gen_config_docs")
    assert (ROOT / "docs" / "config.md").read_text() == gen.render(), (
        "docs/config.md is out of date: run .venv/bin/python tools/gen_config_docs.py")
