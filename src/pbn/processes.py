"""The graph's OS processes: their environment, starting them (output prefixed with the role,
SCHED_FIFO on the control chain if asked), and stopping them in order.

Isolation: ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST and a ROS_DOMAIN_ID (domain_choice: --domain >
graph.domain_id > an exported ROS_DOMAIN_ID > one picked per run), claimed per (domain, namespace). Stopping: the sim/driver first, then the others in reverse
start order, the recorder last; each SIGINT -> SIGTERM -> SIGKILL after timeouts.
"""

from __future__ import annotations

import fcntl
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from pbn_interfaces_py.authority import KEY_ENV, KEY_FILE_ENV, new_key
from pbn_interfaces_py.errors import ConfigError, PbnError

from .config import RunConfig
from .graph import NodeSpec

CHAIN_ROLES = ("sim", "tracker", "estimator", "hlc", "llc", "allocator")  # the pose -> command path
# what gets graph.realtime_priority (SCHED_FIFO): the chain, and the supervisor that watches it (on
# the normal scheduler a loaded machine starved it into false halts of a healthy FIFO chain)
REALTIME_ROLES = (*CHAIN_ROLES, "safety")
RECORDER = "recorder"
FOXGLOVE = "foxglove"  # pbn run --foxglove's live view
SINKS = (RECORDER, FOXGLOVE)  # the processes that only read the graph: stopped last


class GraphError(PbnError):
    """A node of the graph died, or the graph did not connect or stalled."""


def _load_prctl():
    """libc's prctl (Linux), loaded here: a child between fork and exec must not import anything."""
    import ctypes

    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()
PR_SET_PDEATHSIG = 1


def _die_with_parent(parent: int) -> None:
    """In a child before exec: SIGTERM it when pbn run (pid `parent`) dies, kill -9 included, so
    that no node outlives its orchestrator (PR_SET_PDEATHSIG; where it is missing, the actuator's
    heartbeat watch, safety.orchestrator_timeout, still stops the insertion). A parent already
    gone by then is caught by the getppid check."""
    if _PRCTL is not None:
        _PRCTL(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)


class Proc:
    def __init__(self, spec: NodeSpec, env: dict, rt_priority: int = 0):
        self.spec = spec
        python = spec.argv[0] == sys.executable
        parent = os.getpid()

        def pre() -> None:  # in the child, before exec
            _die_with_parent(parent)
            if rt_priority:  # so that every thread it starts (DDS's too) inherits it
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))
            if python:
                # a pbn node sets its SIGINT handler first thing in run_node; until then (imports,
                # ~0.5 s) a SIGINT from a stop would print a KeyboardInterrupt traceback per node,
                # burying the one error that matters. Ignored there, SIGTERM ends it 1 s later.
                signal.signal(signal.SIGINT, signal.SIG_IGN)

        self.p = subprocess.Popen(spec.argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                  text=True, bufsize=1, preexec_fn=pre)  # noqa: PLW1509 - pre() only
        # makes lock-free system calls (prctl, getppid, sched_setscheduler, signal), nothing that could wait on a
        # lock another thread held at fork
        self.thread = threading.Thread(target=self._pump, daemon=True)
        self.thread.start()

    def _pump(self) -> None:
        for line in self.p.stdout:  # type: ignore[union-attr]
            sys.stderr.write(f"[{self.spec.role}] {line}")


def start_processes(specs: list[NodeSpec], env: dict, rt_priority: int, into: list[Proc]) -> list[Proc]:
    """One process per spec, in order, appended to `into` as each starts (so that a failure to
    start one leaves the others to be stopped); `rt_priority` (SCHED_FIFO) for REALTIME_ROLES."""
    for s in specs:
        into.append(Proc(s, env, rt_priority if any(s.plays(r) for r in REALTIME_ROLES) else 0))
    return into


def stop_all(procs: list[Proc], grace: float = 1.0) -> None:
    """Stop the graph in order: SIGINT to each (in the given order), then SIGTERM, then SIGKILL
    to whatever is still alive after `grace` seconds per stage."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in procs if p.p.poll() is None]
        if not alive:
            break
        for p in alive:
            try:
                p.p.send_signal(sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(p.p.poll() is None for p in alive):
            time.sleep(0.01)
    for p in procs:
        p.p.wait()
        p.thread.join(1.0)


SINK_GRACE_S = 6.0  # s per stop stage for the recorder and the live view: more than the recorder's drain


def stop_in_order(procs: list[Proc]) -> None:
    """The sim/driver first (no more actuation), then the others in reverse start order; the
    recorder and the live view (SINKS) last, once nothing else publishes."""
    graph = [p for p in procs if p.spec.role not in SINKS]
    sim_first = [p for p in graph if p.spec.plays("sim")] + [p for p in reversed(graph) if not p.spec.plays("sim")]
    stop_all(sim_first)
    stop_all([p for p in procs if p.spec.role in SINKS], grace=SINK_GRACE_S)


def check_realtime(priority: int) -> None:
    """Fail before any process starts if SCHED_FIFO at `priority` is not permitted (probed on
    this process, which then returns to the normal scheduler)."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError) as exc:
        raise ConfigError("graph.realtime_priority", priority, (
            f"0, or a priority this user may take ({exc.strerror}): run as root, or grant it with "
            "`ulimit -r 99` / '@realtime - rtprio 99' in /etc/security/limits.conf (README 'Real-time priority')")) from exc
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))


DOMAIN_ENV = "ROS_DOMAIN_ID"
DOMAIN_MAX = 101  # domains above 101 collide with Linux's ephemeral ports (ROS 2 docs, "The ROS_DOMAIN_ID")
DOMAIN_DIR = Path(tempfile.gettempdir()) / "pbn-domains"


def domain_choice(cli: int | None, cfg: RunConfig, environ=None) -> tuple[int | None, str]:
    """(domain, where it comes from) by precedence: `pbn run --domain`, graph.domain_id (>= 0), an
    exported ROS_DOMAIN_ID (ConfigError naming it if it is not an integer 0-101; empty = unset),
    else (None, "picked"): claim_domain picks a free one. Printed at start with its source."""
    if cli is not None:
        if not 0 <= cli <= DOMAIN_MAX:
            raise ConfigError("--domain", cli, f"an integer 0-{DOMAIN_MAX} (the Linux-safe ROS_DOMAIN_ID range)")
        return cli, "--domain"
    if cfg.graph.domain_id >= 0:
        return cfg.graph.domain_id, "graph.domain_id"
    text = (os.environ if environ is None else environ).get(DOMAIN_ENV, "").strip()
    if not text:
        return None, "picked"
    if not text.isdigit() or int(text) > DOMAIN_MAX:
        raise ConfigError(DOMAIN_ENV, text, f"an integer 0-{DOMAIN_MAX} in the environment (the Linux-safe range; "
                          "higher ids collide with ephemeral ports), or unset it to let pbn run pick a domain")
    return int(text), DOMAIN_ENV


def lock_name(domain: int, namespace: str = "") -> str:
    """The file stem of a (domain, namespace) claim: `5`, or `5@lab.rig_a` under /lab/rig_a."""
    return f"{domain}@{namespace.strip('/').replace('/', '.')}" if namespace else str(domain)


def key_file_for(domain: int, namespace: str = "") -> Path:
    """Where the pbn run of (domain, namespace) on this machine leaves its key (DomainLock.write_key)
    for `pbn resume` (same user): $TMPDIR/pbn-domains/<domain>[@<namespace>].key."""
    return DOMAIN_DIR / f"{lock_name(domain, namespace)}.key"


class DomainLock:
    """This machine's claim on a ROS domain and namespace for one pbn run: an exclusive flock on
    $TMPDIR/pbn-domains/<N>[@<namespace>].lock, held while the run lives (the kernel drops it when
    the process dies, kill -9 included), so that two pbn runs here never share a domain unless
    they run under different namespaces (pbn_interfaces_py.namespace: their names never meet)."""

    DIR = DOMAIN_DIR

    def __init__(self, domain: int, namespace: str = ""):
        self.domain, self.namespace = domain, namespace
        self.source = "given"  # (claim_domain: --domain, graph.domain_id, ROS_DOMAIN_ID or picked)
        self.DIR.mkdir(exist_ok=True)
        self.f = open(self.DIR / f"{lock_name(domain, namespace)}.lock", "a+")  # noqa: SIM115 - held until release()
        try:
            fcntl.flock(self.f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            self.f.seek(0)
            holder = self.f.read().strip() or "?"
            self.f.close()
            raise DomainBusy(domain, holder, namespace) from None
        self.f.truncate(0)
        self.f.write(str(os.getpid()))
        self.f.flush()

    def key_file(self) -> Path:
        return key_file_for(self.domain, self.namespace)

    def write_key(self, key_hex: str) -> bool:
        """Leave the run's key where `pbn resume --domain N` (same user) finds it (key_file_for):
        mode 0600, never following a link; removed by release(). False if it could not be written."""
        f = self.key_file()
        try:
            f.unlink(missing_ok=True)
            fd = os.open(f, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
        except OSError:
            return False
        with os.fdopen(fd, "w") as out:
            out.write(key_hex + "\n")
        self.wrote_key = True
        return True

    def release(self) -> None:
        if getattr(self, "wrote_key", False):
            self.key_file().unlink(missing_ok=True)
            self.wrote_key = False
        if not self.f.closed:
            self.f.close()


class DomainBusy(GraphError):
    def __init__(self, domain: int, holder: str, namespace: str = ""):
        self.domain, self.namespace = domain, namespace
        where = f"ROS_DOMAIN_ID={domain}" + (f" under namespace {namespace}" if namespace else "")
        super().__init__(f"{where} is in use by another pbn run on this machine (pid {holder}): choose another "
                         "domain (--domain, graph.domain_id 0-101 or ROS_DOMAIN_ID; none of them = pick a free one) "
                         "or another namespace (--namespace, graph.namespace)")


def claim_domain(cfg: RunConfig, cli_domain: int | None = None, environ=None) -> DomainLock:
    """The lock of the domain domain_choice gives (DomainBusy if another pbn run here holds it
    under this namespace), else of the first domain free under the namespace from 1 + pid % 100
    on (1-100); `lock.source` says where the domain came from (printed at start)."""
    ns = cfg.graph.namespace
    domain, source = domain_choice(cli_domain, cfg, environ)
    if domain is not None:
        lock = DomainLock(domain, ns)
        lock.source = source
        return lock
    start = os.getpid() % 100
    for i in range(100):
        try:
            lock = DomainLock(1 + (start + i) % 100, ns)
        except DomainBusy:
            continue
        lock.source = source
        return lock
    raise GraphError("no free ROS domain on this machine: 100 pbn runs are running (see $TMPDIR/pbn-domains)")


def domain_in_use(domain: int, namespace: str = "") -> bool:
    """Whether a pbn run on this machine holds `domain` (under `namespace`) now (for tests choosing one)."""
    try:
        DomainLock(domain, namespace).release()
    except DomainBusy:
        return True
    return False


# Fast DDS's reliable writers announce unacknowledged samples with a heartbeat every 3 s by
# default: a reader that lost samples (a starved recorder whose shared-memory port overflowed)
# asks for them again only then, and a writer's last samples are acknowledged only then. 50 ms
# recovers within a few control periods; the heartbeats run only while samples are unacknowledged.
FASTDDS_PROFILE = """<?xml version="1.0" encoding="UTF-8"?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="pbn_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""
PROFILE_ENV = "FASTRTPS_DEFAULT_PROFILES_FILE"


def fastdds_profile() -> str:
    """The path of pbn's Fast DDS profile (FASTDDS_PROFILE), written once per content."""
    import hashlib

    path = Path(tempfile.gettempdir()) / f"pbn_fastdds_{hashlib.sha1(FASTDDS_PROFILE.encode()).hexdigest()[:12]}.xml"
    if not path.exists():
        tmp = path.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(FASTDDS_PROFILE)
        os.replace(tmp, path)
    return str(path)


def environment(cfg: RunConfig, domain: int | None = None) -> dict:
    """The graph's process environment: discovery range, static peers, domain id (`domain`, e.g.
    from claim_domain, else domain_choice's or 1 + pid % 100), unbuffered output, the run's key."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = cfg.graph.discovery.upper()  # (only the config opts into a network)
    if cfg.graph.static_peers:
        env["ROS_STATIC_PEERS"] = ";".join(cfg.graph.static_peers)
    if domain is None:
        domain = domain_choice(None, cfg)[0]
        domain = 1 + os.getpid() % 100 if domain is None else domain
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    if not env.get(PROFILE_ENV) and not env.get("FASTDDS_DEFAULT_PROFILES_FILE"):
        env[PROFILE_ENV] = fastdds_profile()  # (a user's own profile wins)
    if not env.get(KEY_ENV) and not env.get(KEY_FILE_ENV):
        env[KEY_ENV] = new_key()  # this run's (pbn_interfaces_py.authority); never on the wire
    return env
