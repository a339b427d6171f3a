"""The layering of src/ (issue 12), from every import of every module (function-local and
`importlib.import_module("literal")` ones included), parsed with `ast`:

- `pbn_interfaces_py`, the pure contract, imports no other pbn package and nothing of ROS;
- `pbn_ros`, the ROS runtime, imports only pbn_interfaces_py among pbn packages;
- role packages never import `pbn`, the application, or `pbn_fast`, its compiled twin (one layer with
  `pbn`: it builds pbn's RunResult from pbn's RunConfig, and pbn imports it optionally; a top-level
  package of its own so that numba's on-disk cache and a missing numba stay apart from pbn);
- controllers never import the plant or the drivers (pbn_sim, pbn_drivers);
- in role packages only node modules (node.py, *_node.py) import rclpy, pbn_ros or ROS messages;
- the packages import each other without cycles, and so do the modules of each package.
"""

from __future__ import annotations

import ast
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src"

CONTRACT = "pbn_interfaces_py"
RUNTIME = "pbn_ros"
APP = "pbn"
FAST = "pbn_fast"  # the application's compiled twin: one layer with APP (module docstring)
CONTROLLERS = {"pbn_hlc", "pbn_llc", "pbn_allocator", "pbn_estimator"}
ROLES = CONTROLLERS | {"pbn_sim", "pbn_drivers", "pbn_safety", "pbn_tracking", "pbn_record", "pbn_estimator", "pbn_foxglove"}
PACKAGES = {CONTRACT, RUNTIME, APP, FAST} | ROLES


def layer(package: str) -> str:
    """The layer of a package: its own name, pbn for pbn_fast."""
    return APP if package == FAST else package


@dataclass(frozen=True)
class Import:
    file: str    # relative to the repository, e.g. src/pbn_hlc/stepper.py
    line: int
    module: str  # the importing module, e.g. pbn_hlc.stepper
    target: str  # the imported module, e.g. pbn_ros.msgs

    @property
    def package(self) -> str:
        return self.module.split(".")[0]

    @property
    def target_package(self) -> str:
        return self.target.split(".")[0]

    def __str__(self) -> str:
        return f"{self.file}:{self.line} imports {self.target}"


def _is_module(name: str) -> bool:
    p = SRC.joinpath(*name.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _module_name(path: Path) -> str:
    parts = path.relative_to(SRC).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports_of(source: str, module: str, is_package: bool = False, file: str = "") -> list[Import]:
    """Every import in `source`, module `module`: `import a.b`, `from a import b` (a.b if b is a
    module of src/, else a), relative imports, at any depth, and import_module("a.b")."""
    package = module if is_package else module.rpartition(".")[0]
    out = []
    for node in ast.walk(ast.parse(source)):
        targets: list[str] = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")
                parent = ".".join(parts[:len(parts) - node.level + 1])
                base = f"{parent}.{base}" if base else parent
            targets = [f"{base}.{a.name}" if _is_module(f"{base}.{a.name}") else base for a in node.names]
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) \
                and isinstance(node.args[0].value, str) \
                and (getattr(node.func, "attr", None) == "import_module" or getattr(node.func, "id", None) in
                     ("import_module", "__import__")):
            targets = [node.args[0].value]
        out += [Import(file, node.lineno, module, t) for t in dict.fromkeys(targets)]
    return out


def all_imports() -> list[Import]:
    out = []
    for path in sorted(SRC.rglob("*.py")):
        out += imports_of(path.read_text(), _module_name(path), path.name == "__init__.py",
                          str(path.relative_to(SRC.parent)))
    return out


def _ros_modules() -> set[str]:
    """Top-level modules installed by a ROS 2 distribution (ros-* wheels)."""
    return {m for m, dists in importlib.metadata.packages_distributions().items()
            if any(d.lower().startswith("ros-") for d in dists)}


ROS_INSTALLED = _ros_modules()


def is_ros(target: str) -> bool:
    top = target.split(".")[0]
    return top in ROS_INSTALLED or top in ("rclpy", "builtin_interfaces") or top.startswith(("rosidl", "rcl", "rmw")) \
        or top.endswith(("_msgs", "_srvs", "_actions")) or (top.endswith("_interfaces") and top not in PACKAGES)


def is_node_module(module: str) -> bool:
    name = module.rpartition(".")[2]
    return name == "node" or name.endswith("_node")


def violations(imports: list[Import]) -> list[str]:
    out = []
    for i in imports:
        p, q = i.package, i.target_package
        other_pbn = q in PACKAGES and q != p
        if p == CONTRACT and other_pbn:
            out.append(f"{i} (the contract, pbn_interfaces_py, imports no other pbn package)")
        if p == CONTRACT and is_ros(i.target):
            out.append(f"{i} (the contract, pbn_interfaces_py, imports nothing of ROS)")
        if p == RUNTIME and other_pbn and q != CONTRACT:
            out.append(f"{i} (the ROS runtime, pbn_ros, imports only pbn_interfaces_py among pbn packages)")
        if p in ROLES and layer(q) == APP:
            out.append(f"{i} (a role package never imports the application, pbn or pbn_fast)")
        if p in CONTROLLERS and q in ("pbn_sim", "pbn_drivers"):
            out.append(f"{i} (a controller never imports the plant or the drivers)")
        if p in ROLES and not is_node_module(i.module) and (q == RUNTIME or is_ros(i.target)):
            out.append(f"{i} (in a role package only node modules, node.py or *_node.py, import rclpy, "
                       "pbn_ros or ROS messages)")
    return out


def cycles(edges: dict[str, dict[str, Import]]) -> list[list[str]]:
    """The strongly connected components with more than one node (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on.add(v)
        for w in edges.get(v, {}):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return found


def describe_cycles(edges: dict[str, dict[str, Import]]) -> list[str]:
    """Each cycle with the import behind every edge inside it."""
    out = []
    for comp in cycles(edges):
        inside = [str(i) for v in comp for w, i in sorted(edges[v].items()) if w in comp]
        out.append(" <-> ".join(comp) + ":\n    " + "\n    ".join(inside))
    return out


def _graph(imports: list[Import], key) -> dict[str, dict[str, Import]]:
    edges: dict[str, dict[str, Import]] = {}
    for i in imports:
        a, b = key(i)
        if a is not None and b is not None and a != b:
            edges.setdefault(a, {}).setdefault(b, i)  # the first import of b in a stands for the edge
    return edges


def _report(what: str, lines: list[str]) -> str:
    return f"{len(lines)} {what}:\n" + "\n".join(lines)


IMPORTS = all_imports()


def test_every_package_under_src_has_a_layer():
    found = {p.name for p in SRC.iterdir() if (p / "__init__.py").is_file()}
    assert found == PACKAGES, f"classify in tests/test_layers.py: {sorted(found ^ PACKAGES)}"


def test_imports_keep_the_layer_rules():
    bad = violations(IMPORTS)
    assert not bad, _report("imports break the layer rules", bad)


def test_the_packages_import_each_other_without_cycles():
    edges = _graph(IMPORTS, lambda i: (layer(i.package), layer(i.target_package) if i.target_package in PACKAGES
                                       and layer(i.target_package) != layer(i.package) else None))
    bad = describe_cycles(edges)
    assert not bad, _report("import cycles between packages", bad)


def test_the_modules_of_a_package_import_each_other_without_cycles():
    edges = _graph(IMPORTS, lambda i: (i.module, i.target if layer(i.target_package) == layer(i.package)
                                       and _is_module(i.target) else None))
    bad = describe_cycles(edges)
    assert not bad, _report("import cycles between the modules of a package", bad)


# ------------------------------------------------------------------------- the checker itself
SAMPLE = '''
import numpy as np, pbn_ros.msgs
from . import config
from .path import Path
from pbn_sim import plant
from pbn_interfaces_py import topics as tp, ConfigError

def f():
    import rclpy
    from geometry_msgs.msg import PoseStamped
    importlib.import_module("pbn.run")
'''


def test_the_checker_finds_every_kind_of_import_and_names_file_line_and_rule():
    found = imports_of(SAMPLE, "pbn_hlc.core", file="src/pbn_hlc/core.py")
    assert [(i.line, i.target) for i in found] == [
        (2, "numpy"), (2, "pbn_ros.msgs"), (3, "pbn_hlc.config"), (4, "pbn_hlc.path"), (5, "pbn_sim.plant"),
        (6, "pbn_interfaces_py.topics"), (6, "pbn_interfaces_py"), (9, "rclpy"), (10, "geometry_msgs.msg"),
        (11, "pbn.run")]
    bad = violations(found)
    assert "src/pbn_hlc/core.py:2 imports pbn_ros.msgs (in a role package only node modules" in bad[0]
    assert [b.split(" (")[0] for b in bad] == ["src/pbn_hlc/core.py:2 imports pbn_ros.msgs",
                                               "src/pbn_hlc/core.py:5 imports pbn_sim.plant",
                                               "src/pbn_hlc/core.py:9 imports rclpy",
                                               "src/pbn_hlc/core.py:10 imports geometry_msgs.msg",
                                               "src/pbn_hlc/core.py:11 imports pbn.run"]
    assert not violations(imports_of(SAMPLE.replace("pbn_sim import plant", "pbn_safety import gate")
                                     .replace('"pbn.run"', '"x"'), "pbn_hlc.node"))  # a node module may use ROS
    assert [i.target for i in imports_of("from .. import path\nfrom ..x import y\n", "pbn_hlc.sub.core")] == \
        ["pbn_hlc.path", "pbn_hlc.x"]  # relative, two levels up
    contract = violations(imports_of("import rcl_interfaces.msg\nfrom pbn_hlc import x\n", "pbn_interfaces_py.a"))
    assert len(contract) == 2 and "nothing of ROS" in contract[0] and "no other pbn package" in contract[1]


def test_the_cycle_finder():
    i = Import("f.py", 1, "a", "b")
    assert cycles({"a": {"b": i}, "b": {"c": i}, "c": {"a": i}, "d": {"a": i}}) == [["a", "b", "c"]]
    assert cycles({"a": {"b": i}, "b": {}, "c": {"b": i}}) == []
    assert describe_cycles({"a": {"b": i}, "b": {"a": Import("g.py", 7, "b", "a")}}) == \
        ["a <-> b:\n    f.py:1 imports b\n    g.py:7 imports a"]
