"""Signed safety messages: who may clear a halt, and whose heartbeat counts.

ROS 2 here has no authentication (the Fast DDS wheels carry no security plugins, so no SROS2):
any process on the domain can publish anything, under any node or status name. So the safety
state does not trust the domain. Anyone may *halt* (a stray `true` on /pbn/halt only stops the
needle); but what lets the needle go on is signed with a per-run secret key that never goes on
the wire:

- resume grants of the safety supervisor and the heartbeat of `pbn run`, as tokens on
  /pbn/authority (std_msgs/String);
- a user's resume request (`pbn resume`), on /pbn/resume (std_msgs/String): the supervisor
  grants only signed requests;
- every pbn node's /diagnostics status (its heartbeat), as the `auth` value;
- the safety supervisor's answers on its services (/pbn/safety/*), as their `auth` value, so that
  `pbn resume` never reports a resume an impostor's server made up.

A token is `pbn1 <kind> <sender> <seq> <t_ns> <mac>`: HMAC-SHA256 over the rest, truncated to
128 bits; t_ns is the signer's wall clock (time.time_ns). `seq` increases per (kind, sender) and
a verifier accepts each only once and only within MAX_AGE_S of its own clock, so a recorded token
cannot be replayed, in this run or a later one (two PCs must keep their clocks within that of each
other: NTP/chrony). The key: `pbn run` makes a fresh one per run and gives it to the processes
it starts in $PBN_HALT_KEY (hex), and writes it for `pbn resume` to a file only its user can read
(pbn.processes.DomainLock, removed at the end); nodes on another machine (graph.external) read
the same key from the file named by $PBN_HALT_KEY_FILE (README "Across machines"). Without a key a node
cannot verify anything: every halt is final and no heartbeat counts as signed.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
from dataclasses import dataclass

from .errors import ConfigError

KEY_ENV = "PBN_HALT_KEY"
KEY_FILE_ENV = "PBN_HALT_KEY_FILE"
VERSION = "pbn1"
RESUME, HEARTBEAT, DIAGNOSTICS, REQUEST = "resume", "heartbeat", "diagnostics", "request"
VERDICT = "verdict"  # the supervisor's signed service answers (pbn_safety.answers), checked by pbn halt|status|resume
KINDS = (RESUME, HEARTBEAT, DIAGNOSTICS, REQUEST, VERDICT)
MAC_HEX = 32  # 128 bits
MAX_AGE_S = 2.0  # a token older (or newer) than this by the verifier's clock is refused


def new_key() -> str:
    """A fresh key, 256 bits as hex (what $PBN_HALT_KEY holds)."""
    return secrets.token_hex(32)


def load_key(env=None) -> bytes | None:
    """The key from $PBN_HALT_KEY (hex) or the file named by $PBN_HALT_KEY_FILE (hex text, the
    first line); None if neither is set. ConfigError for a key that is not usable."""
    env = os.environ if env is None else env
    text, where = env.get(KEY_ENV), KEY_ENV
    if not text and env.get(KEY_FILE_ENV):
        where = env[KEY_FILE_ENV]
        try:
            with open(where, encoding="ascii") as f:
                text = f.readline()
        except (OSError, UnicodeDecodeError) as exc:
            raise ConfigError(KEY_FILE_ENV, where, f"a readable text file holding a hex key ({exc})") from exc
    if not text:
        return None
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise ConfigError(where, "<hidden>", "a hex key, e.g. from `python -c 'import secrets; "
                                             "print(secrets.token_hex(32))'`") from None
    if len(key) < 16:
        raise ConfigError(where, "<hidden>", "a key of at least 16 bytes (32 hex digits)")
    return key


def _mac(key: bytes, body: str) -> str:
    return hmac.new(key, body.encode(), hashlib.sha256).hexdigest()[:MAC_HEX]


@dataclass(frozen=True)
class Token:
    kind: str
    sender: str
    seq: int
    t_ns: int


class Signer:
    """Signs tokens of one sender; each call takes the next sequence number."""

    def __init__(self, key: bytes, sender: str):
        if not sender or " " in sender:
            raise ValueError(f"sender {sender!r}: a non-empty name without spaces")
        self.key, self.sender, self.seq = key, sender, 0

    def sign(self, kind: str, now_ns: int, extra: str = "") -> str:
        """A token of `kind` signed at wall time now_ns; `extra` (e.g. a diagnostics status' name)
        is covered by the MAC but not included: the verifier must be given the same text."""
        self.seq += 1
        body = f"{VERSION} {kind} {self.sender} {self.seq} {int(now_ns)}"
        return f"{body} {_mac(self.key, body + ' ' + extra)}"


class Verifier:
    """Checks tokens and accepts each (kind, sender, seq) at most once, in increasing order."""

    def __init__(self, key: bytes | None):
        self.key = key
        self.last: dict[tuple[str, str], int] = {}
        self.rejected = 0

    def verify(self, text: str, now_ns: int, extra: str = "") -> Token | None:
        """The token if it is well formed, signed with our key, within MAX_AGE_S of now_ns (our
        wall clock) and newer than the last accepted one of its kind and sender; else None
        (counted in `rejected`)."""
        tok = self._check(text, now_ns, extra)
        if tok is None:
            self.rejected += 1
        else:
            self.last[(tok.kind, tok.sender)] = tok.seq
        return tok

    def _check(self, text: str, now_ns: int, extra: str) -> Token | None:
        if self.key is None or not isinstance(text, str):
            return None
        parts = text.split(" ")
        if len(parts) != 6 or parts[0] != VERSION or parts[1] not in KINDS or not (
                parts[3].isdigit() and parts[4].isdigit()):
            return None
        body, mac = " ".join(parts[:5]), parts[5]
        if not hmac.compare_digest(mac, _mac(self.key, body + " " + extra)):
            return None
        tok = Token(parts[1], parts[2], int(parts[3]), int(parts[4]))
        if abs(now_ns - tok.t_ns) > MAX_AGE_S * 1e9:
            return None  # recorded earlier (a replay), or the clocks disagree
        if tok.seq <= self.last.get((tok.kind, tok.sender), 0):
            return None  # a replay (or out of order)
        return tok
