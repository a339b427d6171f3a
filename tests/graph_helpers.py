"""Helpers for tests that start the real node graph: every graph gets a ROS_DOMAIN_ID of its own
(with ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, set by pbn run), so runs cannot see each other."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import yaml

from pbn.config import load_config

ROOT = Path(__file__).resolve().parents[1]
_DOMAIN = [10 + os.getpid() % 60]  # <= 101 on Linux (higher ids collide with ephemeral ports)


def interrupt(p: subprocess.Popen, timeout: float = 10.0) -> int:
    """Ctrl-C one node process (SIGINT), SIGKILL it after `timeout` s; its exit code."""
    import signal

    p.send_signal(signal.SIGINT)
    try:
        return p.wait(timeout)
    except subprocess.TimeoutExpired:
        p.kill()
        return p.wait()


def free_port() -> int:
    """A TCP port on 127.0.0.1 that nobody listens on now (for OpenIGTLink tests)."""
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def next_domain() -> int:
    """The next domain (10-99) that no pbn run on this machine holds (pbn.processes.DomainLock):
    several test sessions may run at once."""
    from pbn.processes import domain_in_use

    for _ in range(90):
        _DOMAIN[0] = 10 + (_DOMAIN[0] - 9) % 90
        if not domain_in_use(_DOMAIN[0]):
            return _DOMAIN[0]
    return _DOMAIN[0]


def config(duration: float, **graph):
    """config/case1.yaml with the given duration (s) and graph overrides, on a fresh domain."""
    cfg = load_config(ROOT / "config/case1.yaml")
    g = dataclasses.replace(cfg.graph, domain_id=next_domain(), **graph)
    return dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, duration=duration), graph=g)


def pids(text: str) -> dict[str, int]:
    """{role: pid} from pbn run's 'started ...' line."""
    return {role: int(pid) for role, pid in re.findall(r"(\w+) \(pid (\d+)\)", text)}


def gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split()[2] == "Z"  # reaped soon; not running


def start_pbn_run(tmp_path: Path, *extra: str, duration: float | None = None,
                  sections: dict | None = None) -> subprocess.Popen:
    """`pbn run` on Case 1 as a subprocess in its own session (so a test can Ctrl-C its group);
    `sections` adds config sections (e.g. {"faults": {...}}). The domain is in p.domain_id."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    cfg_file = tmp_path / "cfg.yaml"
    data = yaml.safe_load((ROOT / "config/case1.yaml").read_text())
    data["graph"] = {"domain_id": next_domain()}
    if duration is not None:
        data["sim"]["duration"] = duration
    for k, v in (sections or {}).items():
        data.setdefault(k, {}).update(v)
    cfg_file.write_text(yaml.safe_dump(data))
    p = subprocess.Popen([sys.executable, "-m", "pbn.cli", "run", "--config", str(cfg_file), "--out",
                          str(tmp_path / "out"), "--quiet", "--no-figures", *extra], stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=env, start_new_session=True)
    p.domain_id = data["graph"]["domain_id"]
    return p


def read_until(p: subprocess.Popen, marker: str, timeout: float = 60.0) -> str:
    lines = []
    deadline = time.monotonic() + timeout
    for line in p.stdout:
        lines.append(line)
        if marker in line or time.monotonic() > deadline:
            break
    return "".join(lines)
