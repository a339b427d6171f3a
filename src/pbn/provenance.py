"""How a run was made, stored in its bag so that the bag alone says it: the resolved config, the
pbn version and git revision, the command line, the interpreter and ROS distribution."""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
import sys
from pathlib import Path

import yaml

from pbn_interfaces_py.schema import to_dict

from . import __version__

REPO = Path(__file__).resolve().parents[2]


def git_revision(repo: Path = REPO) -> str:
    """`<sha>` (`<sha>-dirty` with uncommitted changes), or '' outside a git checkout."""
    if not (repo / ".git").exists():
        return ""
    try:
        sha = subprocess.run(["git", "-C", str(repo), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=5).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(repo), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=5).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return f"{sha}-dirty" if sha and dirty else sha


def config_yaml(cfg) -> str:
    """The fully resolved run configuration (every default filled in) as YAML."""
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)


def provenance(cfg, *, clock: str, argv: list[str] | None = None) -> dict[str, str]:
    """The `pbn` metadata record of a bag (string values, as MCAP metadata requires)."""
    return {
        "config_yaml": config_yaml(cfg),
        "config_name": cfg.name,
        "pbn_version": __version__,
        "git_revision": git_revision(),
        "command_line": json.dumps(list(sys.argv if argv is None else argv)),
        "clock_mode": clock,
        "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "ros_distro": "jazzy",
    }
