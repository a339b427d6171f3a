"""docs/config.md: every config key of a run, from the validated dataclasses themselves; and the
README's table of live and read-only parameters.

For each section of `pbn.config.RunConfig`: key, default, allowed values (range, unit, choices),
whether its ROS parameter may change while the graph runs (`spec(live=True)`,
pbn_interfaces_py.live) and doc string, as `pbn_interfaces_py.schema` validates them; plus, per
shipped config in config/, the values it sets that differ from the defaults. So the reference is
always what the code accepts. In README.md the block between the `live-params` markers is the
live/read-only table of the sections whose nodes take live changes. tests/test_docs.py and
tests/pbn/test_live_params.py fail when either is out of date.

    .venv/bin/python tools/gen_config_docs.py [--check]
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "docs" / "config.md"
README = ROOT / "README.md"
BEGIN, END = "<!-- live-params:begin (tools/gen_config_docs.py) -->", "<!-- live-params:end -->"
# the sections whose nodes apply live changes (declare_config with on_change), with those nodes
LIVE_NODES = {"hlc": "/hlc", "llc": "/llc", "allocator": "/allocator"}


def _value(v) -> str:
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(x) for x in v) + "]" if len(v) <= 6 else f"[{len(v)} values]"
    if isinstance(v, str):
        return repr(v) if v else "''"
    return str(v)


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def section_table(name: str, cls) -> list[str]:
    from pbn_interfaces_py.schema import describe_range

    defaults = cls()
    lines = [f"### `{name}`", "", (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else "", "",
             "| key | default | allowed | at run time | meaning |", "|---|---|---|---|---|"]
    for f in dataclasses.fields(cls):
        md = dict(f.metadata)
        if dataclasses.is_dataclass(getattr(defaults, f.name)):
            continue
        allowed = describe_range(md) if md and (md.get("lo") is not None or md.get("hi") is not None
                                                 or md.get("choices")) else (md.get("unit") or "")
        when = "**live**" if md.get("live") and name in LIVE_NODES else "read-only"
        lines.append(f"| `{name}.{f.name}` | {_cell(_value(getattr(defaults, f.name)))} | {_cell(allowed)} | "
                     f"{when} | {_cell(md.get('doc', ''))} |")
    return lines + [""]


def shipped_table() -> list[str]:
    from pbn.config import RunConfig, load_config

    base = RunConfig()
    lines = ["## What the shipped configs set", "", "Values that differ from the defaults above.", "",
             "| config | key | value |", "|---|---|---|"]
    for path in sorted((ROOT / "config").glob("*.yaml")):
        try:
            cfg = load_config(path)
        except Exception as exc:  # noqa: BLE001 - a template with CHANGE lines, e.g. the rig example
            lines.append(f"| `{path.name}` | (not loadable here: {type(exc).__name__}) | |")
            continue
        for sec in dataclasses.fields(RunConfig):
            a, b = getattr(cfg, sec.name), getattr(base, sec.name)
            if not dataclasses.is_dataclass(a):
                continue
            for f in dataclasses.fields(a):
                va, vb = getattr(a, f.name), getattr(b, f.name)
                if va != vb:
                    lines.append(f"| `{path.name}` | `{sec.name}.{f.name}` | {_cell(_value(va))} |")
    return lines + [""]


def live_table() -> str:
    """The README block: per live section, its node, the live and the read-only keys and why."""
    from pbn.config import RunConfig
    from pbn_interfaces_py.live import live_fields

    defaults = RunConfig()
    lines = [BEGIN, "", "| section | node | live (takes effect at the next step) | read-only (a set is refused, saying why) |",
             "|---|---|---|---|"]
    notes = []
    for name, node in LIVE_NODES.items():
        cls = type(getattr(defaults, name))
        live = live_fields(cls)
        fixed = [f.name for f in dataclasses.fields(cls) if f.name not in live]
        lines.append(f"| `{name}` | `{node}` | {', '.join(f'`{k}`' for k in live)} | {', '.join(f'`{k}`' for k in fixed)} |")
        why = " ".join(ln.strip() for ln in (cls.__doc__ or "").strip().splitlines()[1:] if ln.strip())
        notes.append(f"- `{name}`: {why}")
    others = [f.name for f in dataclasses.fields(RunConfig) if dataclasses.is_dataclass(getattr(defaults, f.name))
              and f.name not in LIVE_NODES]
    lines += ["", *notes, "", "Every other section is read-only on every node: " + ", ".join(f"`{k}`" for k in others)
              + ", and `step.*`. The per-key table is in [docs/config.md](docs/config.md) (column \"at run time\").",
              "", END]
    return "\n".join(lines)


def readme_with_table(text: str) -> str:
    """README.md's text with the live-params block replaced by `live_table()`."""
    i, j = text.find(BEGIN), text.find(END)
    if i < 0 or j < i:
        raise SystemExit(f"README.md has no '{BEGIN}' ... '{END}' block")
    return text[:i] + live_table() + text[j + len(END):]


def render() -> str:
    from pbn.config import RunConfig

    lines = ["# Configuration reference", "",
             "Generated by `tools/gen_config_docs.py` from the config dataclasses (what `pbn` validates); "
             "do not edit by hand.", ""]
    defaults = RunConfig()
    for f in dataclasses.fields(RunConfig):
        v = getattr(defaults, f.name)
        if dataclasses.is_dataclass(v):
            lines += section_table(f.name, type(v))
    return "\n".join(lines + shipped_table())


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/config.md is not what this writes")
    a = ap.parse_args()
    text = render()
    readme = README.read_text()
    if a.check:
        ok = OUT.exists() and OUT.read_text() == text
        print("docs/config.md is up to date" if ok else "docs/config.md is out of date: run tools/gen_config_docs.py")
        ok_readme = readme_with_table(readme) == readme
        print("README.md's live-params table is up to date" if ok_readme
              else "README.md's live-params table is out of date: run tools/gen_config_docs.py")
        return 0 if ok and ok_readme else 1
    OUT.write_text(text)
    README.write_text(readme_with_table(readme))
    print(f"wrote {OUT.relative_to(ROOT)} and the live-params table of {README.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
