"""Optional dependencies: `require` names the extra that installs what is missing; the extras of
the installed metadata are what pyproject.toml says (dask only for `pbn sweep`)."""

from __future__ import annotations

import importlib.metadata
import json
import sys

import pytest

from pbn._optional import MissingExtraError, require
from pbn_interfaces_py.errors import PbnError


def test_an_installed_module_is_returned():
    assert require("json", "none") is json


def test_a_missing_module_names_the_extra_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)  # import of it fails as if absent
    with pytest.raises(MissingExtraError) as e:
        require("dask.distributed", "sweep", "pbn sweep on worker processes")
    msg = str(e.value)
    assert msg.startswith("pbn sweep on worker processes needs dask.distributed")
    assert "pip install 'pbn[sweep]'" in msg
    assert isinstance(e.value, PbnError) and isinstance(e.value, ImportError)  # pbn's CLI: exit 1


def _requires() -> list[str]:
    return [r.replace(" ", "") for r in importlib.metadata.requires("pbn") or []]


def test_dask_is_only_in_the_sweep_extra_and_the_tests_take_every_extra_they_need():
    reqs = _requires()
    dask = [r for r in reqs if r.startswith("dask")]
    assert dask and all(r.endswith('extra=="sweep"') for r in dask), dask
    test_self = [r for r in reqs if r.startswith("pbn[") and r.endswith('extra=="test"')]
    assert len(test_self) == 1 and set(test_self[0][4:test_self[0].index("]")].split(",")) == \
        {"tracking", "serial", "sweep", "tune", "pandas", "report", "foxglove"}, reqs


def test_the_license_is_an_spdx_expression_with_its_file():
    md = importlib.metadata.metadata("pbn")
    assert md["License-Expression"] == "BSD-3-Clause" and "License" not in md
    assert "LICENSE" in (md.get_all("License-File") or [])
