"""Where the Foxglove WebSocket server listens: `HOST:PORT` parsed, checked and explained.

localhost:8765 by default (Foxglove's own default port). The stream is unauthenticated, so a
host that is not a loopback address gets a warning; a port in use is a clear error naming it
and the fix, before any node starts. No rclpy, no foxglove here.
"""

from __future__ import annotations

import ipaddress
import socket
from dataclasses import dataclass

from pbn_interfaces_py.errors import ConfigError

DEFAULT_HOST = "localhost"
DEFAULT_PORT = 8765
OPTION = "--foxglove"  # the option of `pbn run` these values come from (named in errors)


@dataclass(frozen=True)
class Endpoint:
    """host: a name or an address to bind; port: 1-65535 (0: any free port, for tests)."""

    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT

    def __post_init__(self):
        if not self.host or any(c.isspace() for c in self.host):
            raise ConfigError(OPTION, self.host, "a host name or address, e.g. localhost or 0.0.0.0")
        if not 0 <= self.port <= 65535:
            raise ConfigError(OPTION, self.port, "a port 1-65535, e.g. localhost:8765")

    def __str__(self) -> str:
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"

    @property
    def url(self) -> str:
        """What a viewer opens (Foxglove: Open connection -> Foxglove WebSocket)."""
        return f"ws://{self}"


def parse_endpoint(text: str | None) -> Endpoint:
    """`HOST:PORT`, `HOST`, `:PORT` or `PORT` (the missing part defaulted); IPv6 as `[::1]:8765`.
    None or '' is the default, localhost:8765."""
    text = (text or "").strip()
    if not text:
        return Endpoint()
    if text.startswith("["):  # [v6]:port
        host, sep, rest = text[1:].partition("]")
        if not sep or (rest and not rest.startswith(":")):
            raise ConfigError(OPTION, text, "HOST:PORT, e.g. localhost:8765 or [::1]:8765")
        return Endpoint(host, _port(rest[1:], text) if rest else DEFAULT_PORT)
    if text.isdigit():
        return Endpoint(DEFAULT_HOST, _port(text, text))
    host, sep, port = text.rpartition(":")
    if not sep:
        return Endpoint(text, DEFAULT_PORT)
    if ":" in host:
        raise ConfigError(OPTION, text, "an IPv6 address in brackets, e.g. [::1]:8765")
    return Endpoint(host or DEFAULT_HOST, _port(port, text))


def _port(s: str, text: str) -> int:
    if not s.isdigit():
        raise ConfigError(OPTION, text, "HOST:PORT with a numeric port, e.g. localhost:8765")
    return int(s)


def is_loopback(host: str) -> bool:
    """Whether binding `host` only accepts connections from this machine."""
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # another name: whatever it resolves to is reachable from elsewhere
        return False


def exposure_warning(ep: Endpoint) -> str:
    """'' for a loopback address, else a warning: anyone who can reach it sees the stream."""
    if is_loopback(ep.host):
        return ""
    return (f"warning: the Foxglove stream on {ep} is not authenticated: anyone who can reach this address "
            "sees every topic of the graph; use localhost (the default) and an SSH tunnel "
            f"(ssh -L {ep.port}:localhost:{ep.port} ...) to view it from another machine")


def port_in_use_error(ep: Endpoint, reason: str) -> ConfigError:
    """The error for a port another program holds: what, and the fix."""
    return ConfigError(OPTION, str(ep), (
        f"a free port: {ep.port} cannot be bound on {ep.host} ({reason}); another program (another "
        f"pbn run --foxglove?) is listening there: stop it, or choose another port, e.g. --foxglove "
        f"{ep.host}:{ep.port + 1 if ep.port < 65535 else 8766}"))


def check_port_free(ep: Endpoint) -> None:
    """ConfigError (port_in_use_error) unless `ep` can be bound now, as the server will (with
    SO_REUSEADDR, so a port in TIME_WAIT after a previous run counts as free); a host that does
    not resolve to an address of this machine is a ConfigError too."""
    try:
        infos = socket.getaddrinfo(ep.host, ep.port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise ConfigError(OPTION, str(ep), f"a host this machine can resolve ({exc.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(addr)
            s.listen(1)
        except OSError as exc:
            if exc.errno == 99:  # EADDRNOTAVAIL
                raise ConfigError(OPTION, str(ep), "an address of this machine, e.g. localhost or 0.0.0.0") from None
            raise port_in_use_error(ep, exc.strerror or str(exc)) from None
