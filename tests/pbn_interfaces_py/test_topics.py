"""The topic contract: valid and unique names and `pkg/msg/Type`s, the recorded set, the table in
the module's docstring, and the roles' node names (which the default node of each role uses)."""

from __future__ import annotations

import ast
import importlib.util
import re

import pytest

from pbn_interfaces_py import topics as tp

DEFINED = {n: v for n, v in vars(tp).items() if isinstance(v, tp.Topic)}
NAME = re.compile(r"^(/[A-Za-z_][A-Za-z0-9_]*)+$")  # a fully qualified ROS 2 topic name
TYPE = re.compile(r"^[a-z][a-z0-9_]*/msg/[A-Z][A-Za-z0-9]*$")
NODE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


@pytest.mark.parametrize("const", sorted(DEFINED))
def test_every_topic_has_a_valid_name_and_type(const):
    t = DEFINED[const]
    assert NAME.match(t.name), t.name
    assert TYPE.match(t.type) and not t.type.split("/")[0].endswith("_"), t.type
    assert isinstance(t.latched, bool)


def test_names_are_unique_and_every_topic_is_recorded_once():
    names = [t.name for t in DEFINED.values()]
    assert len(names) == len(set(names))
    assert len(tp.RECORDED) == len(set(tp.RECORDED)) == len(DEFINED)
    assert set(tp.RECORDED) == set(DEFINED.values()) and tp.RECORDED == tp.ALL + tp.RECORDED_EXTRA
    assert not set(tp.ALL) & set(tp.RECORDED_EXTRA)
    assert NODE.match(tp.WORLD_FRAME) and NODE.match(tp.TARGET_FRAME)


def test_the_docstring_table_is_the_contract():
    rows = re.findall(r"^\| (/\S+) \| (\w+)/(\w+) \|", tp.__doc__, re.M)
    table = {name: f"{pkg}/msg/{typ}" for name, pkg, typ in rows}
    assert len(rows) == len(table)
    assert table == {t.name: t.type for t in tp.RECORDED}


def test_roles_and_node_names():
    assert len(tp.ROLES) == len(set(tp.ROLES)) and set(tp.NODE_NAMES) == set(tp.ROLES)
    assert len(set(tp.NODE_NAMES.values())) == len(tp.ROLES)
    assert all(NODE.match(n) for n in list(tp.ROLES) + list(tp.NODE_NAMES.values()))


def _node_names_in(module: str) -> set[str]:
    """The string names a module's node classes give rclpy: super().__init__("name", ...) or
    super().__init__(NODE_NAMES["role"], ...)."""
    tree = ast.parse(open(importlib.util.find_spec(module).origin).read())
    found = set()
    for n in ast.walk(tree):
        if isinstance(n, ast.Call) and isinstance(n.func, ast.Attribute) and n.func.attr == "__init__" \
                and isinstance(n.func.value, ast.Call) and getattr(n.func.value.func, "id", "") == "super" and n.args:
            a = n.args[0]
            if isinstance(a, ast.Constant):
                found.add(a.value)
            elif isinstance(a, ast.Subscript) and isinstance(a.slice, ast.Constant):
                found.add(tp.NODE_NAMES[a.slice.value])
    return found


def test_each_role_s_default_node_has_the_role_s_node_name():
    from pbn.config import GraphConfig

    g = GraphConfig()
    for role in tp.ROLES:
        assert tp.NODE_NAMES[role] in _node_names_in(getattr(g, role)), (role, getattr(g, role))
