"""Which ROS domain `pbn run` takes (--domain > graph.domain_id > an exported ROS_DOMAIN_ID > one
picked per run), the claim per (domain, namespace), and the key file pbn resume reads."""

from __future__ import annotations

import dataclasses

import pytest

from pbn import cli
from pbn.config import load_config
from pbn.processes import (DomainBusy, DomainLock, claim_domain, domain_choice, domain_in_use, environment,
                           key_file_for)
from pbn_interfaces_py.errors import ConfigError

from graph_helpers import ROOT


def _cfg(domain_id: int = -1, namespace: str = ""):
    cfg = load_config(ROOT / "config/case1.yaml")
    return dataclasses.replace(cfg, graph=dataclasses.replace(cfg.graph, domain_id=domain_id, namespace=namespace))


def test_the_flag_wins_then_the_config_then_the_environment_then_the_pick():
    env = {"ROS_DOMAIN_ID": "42"}
    assert domain_choice(7, _cfg(9), env) == (7, "--domain")
    assert domain_choice(None, _cfg(9), env) == (9, "graph.domain_id")
    assert domain_choice(None, _cfg(0), env) == (0, "graph.domain_id")  # 0 is a domain, not "unset"
    assert domain_choice(None, _cfg(), env) == (42, "ROS_DOMAIN_ID")
    assert domain_choice(None, _cfg(), {"ROS_DOMAIN_ID": " 0 "}) == (0, "ROS_DOMAIN_ID")
    assert domain_choice(None, _cfg(), {}) == (None, "picked")
    assert domain_choice(None, _cfg(), {"ROS_DOMAIN_ID": ""}) == (None, "picked")  # empty = unset, as in ROS


@pytest.mark.parametrize("bad", ["232", "102", "-1", "abc", "4.5", "0x10"])
def test_a_bad_exported_ros_domain_id_is_a_config_error_naming_it(bad):
    with pytest.raises(ConfigError, match=r"ROS_DOMAIN_ID.*0-101.*unset it"):
        domain_choice(None, _cfg(), {"ROS_DOMAIN_ID": bad})
    assert domain_choice(None, _cfg(5), {"ROS_DOMAIN_ID": bad}) == (5, "graph.domain_id")  # not read when overridden


@pytest.mark.parametrize("bad", [-1, 102, 232])
def test_a_bad_domain_flag_is_a_config_error_naming_it(bad):
    with pytest.raises(ConfigError, match=r"--domain.*0-101"):
        domain_choice(bad, _cfg(), {})


def test_pbn_run_with_a_bad_exported_domain_exits_2_naming_it_before_starting_anything(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", "232")
    code = cli.main(["run", "--config", str(ROOT / "config/case1.yaml"), "--out", str(tmp_path / "out"),
                     "--duration", "1", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "ROS_DOMAIN_ID" in err and "232" in err and "Traceback" not in err, err
    assert not (tmp_path / "out" / "metrics.json").exists()


def test_pbn_run_with_a_bad_namespace_exits_2_naming_the_flag(tmp_path, capsys):
    code = cli.main(["run", "--config", str(ROOT / "config/case1.yaml"), "--out", str(tmp_path / "out"),
                     "--namespace", "rig-a", "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and "--namespace" in err and "rig-a" in err and "Traceback" not in err, err


def test_the_environment_the_processes_get_follows_the_exported_domain(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "33")
    assert environment(_cfg())["ROS_DOMAIN_ID"] == "33"
    assert environment(_cfg(12))["ROS_DOMAIN_ID"] == "12"


def test_claim_takes_the_exported_domain_and_says_so(monkeypatch):
    d = next(d for d in range(60, 100) if not domain_in_use(d))
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    lock = claim_domain(_cfg())
    try:
        assert (lock.domain, lock.source) == (d, "ROS_DOMAIN_ID")
        with pytest.raises(DomainBusy, match=rf"ROS_DOMAIN_ID={d} is in use by another pbn run.*namespace"):
            claim_domain(_cfg())  # a second run here without a namespace: refused, not shared
    finally:
        lock.release()


def test_two_runs_share_a_domain_only_under_different_namespaces():
    d = next(d for d in range(60, 100) if not domain_in_use(d) and not domain_in_use(d, "/rig_a"))
    plain = DomainLock(d)
    a = DomainLock(d, "/rig_a")  # the same domain, another namespace: allowed
    try:
        b = DomainLock(d, "/rig_b")
        b.release()
        with pytest.raises(DomainBusy, match=rf"ROS_DOMAIN_ID={d} under namespace /rig_a is in use"):
            DomainLock(d, "/rig_a")
        with pytest.raises(DomainBusy, match=rf"ROS_DOMAIN_ID={d} is in use"):
            DomainLock(d)
        assert domain_in_use(d, "/rig_a") and domain_in_use(d) and not domain_in_use(d, "/rig_b")
    finally:
        a.release()
        plain.release()
    assert not domain_in_use(d, "/rig_a")


def test_a_picked_domain_is_free_under_the_run_s_namespace_only():
    cfg = _cfg(namespace="/rig_a")
    first = claim_domain(cfg, environ={})
    try:
        second = claim_domain(cfg, environ={})  # the same namespace: another domain
        try:
            assert second.domain != first.domain and first.source == second.source == "picked"
        finally:
            second.release()
    finally:
        first.release()


def test_the_key_file_is_per_domain_and_namespace():
    assert key_file_for(5).name == "5.key"  # (without a namespace: where pbn resume always looked)
    assert key_file_for(5, "/rig_a").name == "5@rig_a.key"
    assert key_file_for(5, "/lab/rig_a").name == "5@lab.rig_a.key"
    assert len({key_file_for(5), key_file_for(5, "/rig_a"), key_file_for(6, "/rig_a")}) == 3
    d = next(d for d in range(60, 100) if not domain_in_use(d, "/rig_k"))
    lock = DomainLock(d, "/rig_k")
    try:
        assert lock.write_key("cd" * 32) and lock.key_file() == key_file_for(d, "/rig_k")
        assert key_file_for(d, "/rig_k").read_text().strip() == "cd" * 32
    finally:
        lock.release()
    assert not key_file_for(d, "/rig_k").exists()


def test_the_processes_get_pbns_fast_dds_profile_unless_the_user_has_one(monkeypatch):
    """The profile (a 50 ms heartbeat of the reliable writers) is valid XML Fast DDS reads, and
    a user's own profile file is never replaced."""
    import xml.etree.ElementTree as ET

    from pbn.processes import PROFILE_ENV

    for k in (PROFILE_ENV, "FASTDDS_DEFAULT_PROFILES_FILE"):
        monkeypatch.delenv(k, raising=False)
    path = environment(_cfg())[PROFILE_ENV]
    ns = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"
    writer = ET.parse(path).getroot().find(f"{ns}data_writer")
    assert writer.get("is_default_profile") == "true"
    period = writer.find(f"{ns}times/{ns}heartbeatPeriod")
    assert (period.find(f"{ns}sec").text, period.find(f"{ns}nanosec").text) == ("0", "50000000")
    monkeypatch.setenv(PROFILE_ENV, "/labs/own.xml")
    assert environment(_cfg())[PROFILE_ENV] == "/labs/own.xml"
    monkeypatch.delenv(PROFILE_ENV)
    monkeypatch.setenv("FASTDDS_DEFAULT_PROFILES_FILE", "/labs/own.xml")
    assert PROFILE_ENV not in environment(_cfg())
