"""Where the live view listens: HOST:PORT parsed with defaults, loopback or not (a warning), and a
port in use refused with a message that names it and the fix."""

from __future__ import annotations

import socket

import pytest

from pbn_foxglove.endpoint import (DEFAULT_HOST, DEFAULT_PORT, Endpoint, check_port_free, exposure_warning,
                                   is_loopback, parse_endpoint)
from pbn_interfaces_py.errors import ConfigError


@pytest.mark.parametrize("text, host, port", [
    (None, "localhost", 8765), ("", "localhost", 8765), ("localhost:9000", "localhost", 9000),
    ("0.0.0.0:8765", "0.0.0.0", 8765), ("127.0.0.1", "127.0.0.1", 8765), ("9001", "localhost", 9001),
    (":9002", "localhost", 9002), ("[::1]:9003", "::1", 9003), ("[::1]", "::1", 8765),
    ("rig-pc.lab:8080", "rig-pc.lab", 8080)])
def test_host_and_port_with_defaults(text, host, port):
    assert parse_endpoint(text) == Endpoint(host, port)


def test_the_default_is_localhost_8765_and_its_url():
    ep = parse_endpoint(None)
    assert (DEFAULT_HOST, DEFAULT_PORT) == ("localhost", 8765)
    assert ep.url == "ws://localhost:8765"
    assert Endpoint("::1", 8765).url == "ws://[::1]:8765"


@pytest.mark.parametrize("text", ["localhost:http", "localhost:70000", "::1:8765", "[::1:8765", "a b:1"])
def test_malformed_values_name_the_option_and_the_form(text):
    with pytest.raises(ConfigError) as e:
        parse_endpoint(text)
    assert "--foxglove" in str(e.value) and ("8765" in e.value.allowed or "host" in e.value.allowed)


@pytest.mark.parametrize("host, loop", [("localhost", True), ("LOCALHOST", True), ("127.0.0.1", True),
                                        ("127.1.2.3", True), ("::1", True), ("0.0.0.0", False),
                                        ("192.168.1.20", False), ("::", False), ("rig-pc.lab", False)])
def test_only_loopback_addresses_are_private(host, loop):
    assert is_loopback(host) is loop
    warning = exposure_warning(Endpoint(host, 8765))
    assert (warning == "") is loop
    if not loop:
        assert "not authenticated" in warning and "localhost" in warning


def test_a_port_in_use_is_refused_naming_it_and_the_fix():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(ConfigError) as e:
            check_port_free(Endpoint("127.0.0.1", port))
    msg = str(e.value)
    assert f"127.0.0.1:{port}" in msg and "--foxglove 127.0.0.1:" in msg and "in use" in msg.lower()
    check_port_free(Endpoint("127.0.0.1", port))  # released: free again


def test_a_host_that_is_not_this_machine_is_refused():
    with pytest.raises(ConfigError) as e:
        check_port_free(Endpoint("192.0.2.1", 8765))  # TEST-NET-1: never a local address
    assert "address of this machine" in e.value.allowed
