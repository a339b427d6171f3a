"""A sink process's exit (pbn_ros.sink.serve): the node is closed and destroyed however the loop
ends, and the exit code says how (0 stopped, 2 a configuration error, 1 anything else)."""

from __future__ import annotations

import pytest

from pbn_interfaces_py.errors import ConfigError, PbnError
from pbn_ros.sink import serve


class Node:
    def __init__(self):
        self.calls = []

    def close(self):
        self.calls.append("close")

    def destroy_node(self):
        self.calls.append("destroy")


def _loop_raising(exc):
    def loop(node, stopped):
        raise exc
    return loop


@pytest.mark.parametrize("exc, code, text", [(None, 0, ""), (ConfigError("recorder.output", "x", "a path"), 2, "config error"),
                                             (PbnError("port 8765 in use"), 1, "port 8765 in use"),
                                             (RuntimeError("boom"), 1, "RuntimeError")])
def test_the_node_is_closed_and_the_exit_code_says_how_it_ended(exc, code, text, capsys):
    node = Node()
    loop = (lambda n, stopped: None) if exc is None else _loop_raising(exc)
    assert serve(lambda: node, loop, lambda: True) == code
    assert node.calls == ["close", "destroy"]
    assert text in capsys.readouterr().err


def test_a_node_that_fails_to_start_is_a_config_error_without_a_node_to_close(capsys):
    def make():
        raise ConfigError("foxglove.listen", "::x", "HOST:PORT")
    assert serve(make, lambda n, s: None, lambda: True) == 2
    assert "foxglove.listen" in capsys.readouterr().err


def test_the_loop_runs_until_stopped():
    node, polls = Node(), iter([False, False, True])
    seen = []

    def loop(n, stopped):
        while not stopped():
            seen.append(1)
    assert serve(lambda: node, loop, lambda: next(polls)) == 0 and len(seen) == 2
