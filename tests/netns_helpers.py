"""Two "hosts" on one machine for tests: two Linux network namespaces joined by a veth pair.

    def test_x(netns_pair):                      # the fixture: skips where it cannot run
        rig = netns_pair.popen("b", [PYTHON, "-m", "pbn_drivers.driver_node", ...], env=...)
        ctl = netns_pair.popen("a", [PYTHON, "-m", "pbn.cli", "run", ...], env=...)
        t_cut = netns_pair.cut()                 # the cable is pulled (both ends down); or cut_at(s)

Each pair gets namespaces and veth names of its own (`pbn<pid>x<n>a`/`b`), so tests (and
parallel pytest runs) never share one. The addresses are fixed, `10.77.0.1/24` on side "a" (the
controller PC) and `10.77.0.2/24` on side "b" (the rig PC): they exist only inside the two
namespaces, so pairs cannot collide. Each namespace has its own `lo` (brought up), so
`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` does not reach the other side: exactly two PCs.

What Fast DDS needs over the veth (measured with a talker/listener, see tests/pbn/test_two_pc.py):
nothing beyond the link being up with its address. The veth is created with the MULTICAST flag,
and Fast DDS sends its SUBNET discovery multicast on each interface itself, so no multicast
route is needed; with LOCALHOST discovery, ROS_STATIC_PEERS=<the other side's address> on
either side is enough (unicast discovery). Shared memory is not used across the namespaces:
with the link down nothing gets through.

`close()` (the fixture's finalizer, also after a failure) kills every process still running in
either namespace (started by this pair: the namespaces are its own), then deletes the
namespaces, which deletes the veth with them.
"""

from __future__ import annotations

import itertools
import os
import shutil
import signal
import subprocess
import sys
import threading
import time

import pytest

PYTHON = sys.executable  # the project's venv python (tests run under it)
ADDR = {"a": "10.77.0.1", "b": "10.77.0.2"}
PREFIX = 24
_COUNTER = itertools.count()


class NetnsError(RuntimeError):
    """A namespace or link operation failed (the message has the command and its stderr)."""


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=30)
    if check and r.returncode != 0:
        raise NetnsError(f"ip {' '.join(args)}: exit {r.returncode}: {r.stderr.strip()}")
    return r


def unavailable() -> str | None:
    """Why namespaces cannot be used here, or None."""
    if os.geteuid() != 0:
        return "needs root (ip netns add, veth)"
    if shutil.which("ip") is None:
        return "needs iproute2's `ip`"
    return None


class NetnsPair:
    """Namespaces `a` and `b` joined by a veth pair; processes started in them; the link cut."""

    def __init__(self, tag: str | None = None):
        tag = tag or f"{os.getpid()}x{next(_COUNTER)}"
        self.ns = {"a": f"pbn{tag}a", "b": f"pbn{tag}b"}
        self.dev = {"a": f"pv{tag}a"[-15:], "b": f"pv{tag}b"[-15:]}  # IFNAMSIZ: 15 characters
        self.addr = dict(ADDR)
        self.procs: list[subprocess.Popen] = []
        self.cuts: list[float] = []  # time.monotonic() of each cut
        self._timers: list[threading.Timer] = []
        self._made: list[str] = []
        try:
            for side in "ab":
                _ip("netns", "add", self.ns[side])
                self._made.append(self.ns[side])
            _ip("link", "add", self.dev["a"], "type", "veth", "peer", "name", self.dev["b"])
            for side in "ab":
                ns, dev = self.ns[side], self.dev[side]
                _ip("link", "set", dev, "netns", ns)
                _ip("-n", ns, "addr", "add", f"{self.addr[side]}/{PREFIX}", "dev", dev)
                _ip("-n", ns, "link", "set", "lo", "up")
                _ip("-n", ns, "link", "set", "dev", dev, "multicast", "on", "up")
        except Exception:
            self.close()
            raise

    # ------------------------------------------------------------------ processes
    def argv(self, side: str, argv: list[str]) -> list[str]:
        """`ip netns exec NS argv...` (ip execs the command: the pid is the command's own)."""
        return ["ip", "netns", "exec", self.ns[side], *map(str, argv)]

    def popen(self, side: str, argv: list[str], **kw) -> subprocess.Popen:
        """Start argv in namespace `side` ("a" or "b"); Popen keywords as usual (env, stdout, ...).
        Tracked: close() kills it if it still runs."""
        p = subprocess.Popen(self.argv(side, argv), **kw)
        self.procs.append(p)
        return p

    def run(self, side: str, argv: list[str], timeout: float = 60.0, **kw) -> subprocess.CompletedProcess:
        kw.setdefault("capture_output", True)
        kw.setdefault("text", True)
        return subprocess.run(self.argv(side, argv), timeout=timeout, **kw)

    def pids(self, side: str) -> list[int]:
        """The processes running in namespace `side` now."""
        r = _ip("netns", "pids", self.ns[side], check=False)
        return [int(w) for w in r.stdout.split()]

    # ------------------------------------------------------------------ the link
    def cut(self) -> float:
        """Pull the cable: both ends of the veth down (each side then has no route to the other).
        Returns time.monotonic() just before the first end went down."""
        t = time.monotonic()
        self.cuts.append(t)
        for side in "ab":
            _ip("-n", self.ns[side], "link", "set", "dev", self.dev[side], "down")
        return t

    def cut_at(self, seconds: float) -> threading.Timer:
        """cut() after `seconds`, from a timer thread; the time is appended to `cuts`."""
        tm = threading.Timer(seconds, self.cut)
        tm.daemon = True
        self._timers.append(tm)
        tm.start()
        return tm

    def restore(self) -> None:
        """Plug the cable back in."""
        for side in "ab":
            _ip("-n", self.ns[side], "link", "set", "dev", self.dev[side], "up")

    def link_up(self) -> bool:
        r = _ip("-n", self.ns["a"], "-o", "link", "show", "dev", self.dev["a"], check=False)
        return r.returncode == 0 and ",UP" in r.stdout.split(">")[0] + ","

    # ------------------------------------------------------------------ cleanup
    def close(self) -> None:
        """Kill what still runs in the namespaces, delete them (and the veth with them). Idempotent."""
        for tm in self._timers:
            tm.cancel()
        for p in self.procs:
            if p.poll() is None:
                p.kill()
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass
        for ns in self._made:  # children the tracked processes left behind in our namespaces
            for pid in self.pids_of(ns):
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 10
        while any(self.pids_of(ns) for ns in self._made) and time.monotonic() < deadline:
            time.sleep(0.05)
        for ns in self._made:
            _ip("netns", "del", ns, check=False)
        self._made = []
        _ip("link", "del", self.dev["a"], check=False)  # only if it never reached its namespace

    @staticmethod
    def pids_of(ns: str) -> list[int]:
        r = _ip("netns", "pids", ns, check=False)
        return [int(w) for w in r.stdout.split()] if r.returncode == 0 else []

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def ros_env(discovery: str = "SUBNET", domain: int | None = None, peers: str | None = None, **extra) -> dict:
    """The environment of a ROS process on one side: this environment with the discovery range,
    the domain and (optionally) ROS_STATIC_PEERS set, unbuffered output."""
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE=discovery, PYTHONUNBUFFERED="1")
    env.pop("ROS_STATIC_PEERS", None)
    if domain is not None:
        env["ROS_DOMAIN_ID"] = str(domain)
    if peers:
        env["ROS_STATIC_PEERS"] = peers
    env.update({k: str(v) for k, v in extra.items()})
    return env


@pytest.fixture
def netns_pair():
    """A NetnsPair for this test, closed afterwards (also on failure); skipped where namespaces
    cannot be made (not root, no `ip`, no netns support)."""
    why = unavailable()
    if why:
        pytest.skip(f"two-namespace test: {why}")
    try:
        pair = NetnsPair()
    except (NetnsError, OSError, subprocess.TimeoutExpired) as exc:
        pytest.skip(f"two-namespace test: cannot create network namespaces and a veth here: {exc}")
    try:
        yield pair
    finally:
        pair.close()
