"""Live gain changes through the nodes' own steppers (pbn.chain.StepChain, as the nodes, the loop
and `pbn replay` run them): a change offered between steps takes effect at the next step, the
cores' state (virtual target, adaptive weights) is kept, a read-only change is refused."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pbn.chain import StepChain
from pbn.config import build_path, load_config
from pbn_interfaces_py.errors import ConfigError

from graph_helpers import ROOT

CFG = load_config(ROOT / "config/case1.yaml")
DT_NS = 10_000_000


def _pose(k: int):
    """A tip that drifts off the path and turns a little: every gain matters."""
    t = k * 0.01
    a = 0.05 * math.sin(t)
    return (CFG.needle.v1 * t, 0.5 + 0.1 * t, 0.3), (0.0, math.sin(a / 2), 0.0, math.cos(a / 2))


def _run(chain: StepChain, steps: int, change=None, at: int = -1):
    cmds, offs, targets, S = [], [], [], (0.0, 0.0, 0.0, 0.0)
    for k in range(steps):
        if k == at:
            change(chain)
        out = chain.step(k * DT_NS, _pose(k), S)
        cmds += [(c.vy, c.vz) for c in out.commands]
        offs += [(o.dy, o.dz) for o in out.offsets]
        targets += [s for _, s in out.targets]
        if out.targets:
            S = out.targets[-1][1]
    return np.array(cmds), np.array(offs), np.array(targets)


def test_an_hlc_gain_changes_the_commands_from_the_next_step_and_keeps_the_virtual_target():
    # the tracker's poses straight to the HLC: with the tip-state filter on, the poses the HLC sees depend on
    # the realised commands (the filter's prediction), and so does s; here s must depend on the poses alone
    cfg = dataclasses.replace(CFG, estimator=dataclasses.replace(CFG.estimator, enabled=False))
    base, live = StepChain(cfg, build_path(cfg)), StepChain(cfg, build_path(cfg))
    c0, _, _ = _run(base, 60)
    s_before = []
    c1, _, _ = _run(live, 60, lambda ch: (s_before.append(ch.hlc.hlc.s),
                                          ch.hlc.set_config(dataclasses.replace(cfg.hlc, kb=2.0))), at=30)
    assert np.array_equal(c0[:30], c1[:30])  # nothing before the change
    assert np.all(c0[30:] != c1[30:])  # from the very next step on the new gain acts
    assert live.hlc.hlc.config.kb == 2.0
    # the virtual target was kept: on the same poses s (eq. 4: Ka, not Kb) runs on exactly as untouched
    assert s_before[0] > 0.0 and live.hlc.hlc.s == base.hlc.hlc.s


def test_an_llc_gain_change_keeps_the_adaptive_weights():
    base, live = StepChain(CFG, build_path(CFG)), StepChain(CFG, build_path(CFG))
    weights = []
    _, o0, _ = _run(base, 41, lambda ch: weights.append(ch.llc.llc.weights), at=40)
    _, o1, _ = _run(live, 41, lambda ch: (weights.append(ch.llc.llc.weights),
                                          ch.llc.set_config(dataclasses.replace(CFG.llc, kp=5.0, gamma=3.0))), at=40)
    assert np.any(weights[0] != 0.0)  # the weights had adapted
    assert np.array_equal(o0[:40], o1[:40]) and not np.array_equal(o0[40], o1[40])
    # the change kept the weights (same state before the step) and the new gains acted on that step
    assert np.array_equal(weights[0], weights[1]) and live.llc.llc.config.kp == 5.0


def test_an_allocator_objective_change_takes_effect_and_bounds_hold():
    live = StepChain(CFG, build_path(CFG))
    new = dataclasses.replace(CFG.allocator, neutral=10.0)
    _, _, t = _run(live, 80, lambda ch: ch.alloc.set_config(new), at=40)
    assert live.alloc.alloc.config.neutral == 10.0
    a = CFG.allocator
    assert np.all(t >= a.b_lower) and np.all(t <= a.b_upper)
    assert np.all(np.abs(np.diff(t, axis=0)) <= a.rate_max * CFG.sim.control_period + 1e-12)
    assert t[-1].mean() > t[39].mean()  # the common mode moves towards the new neutral


def test_a_read_only_change_is_refused_by_every_stepper_and_nothing_is_pending():
    ch = StepChain(CFG, build_path(CFG))
    for stepper, cfg in ((ch.hlc, dataclasses.replace(CFG.hlc, saturate=not CFG.hlc.saturate)),
                         (ch.llc, dataclasses.replace(CFG.llc, n_rbf=CFG.llc.n_rbf + 1)),
                         (ch.alloc, dataclasses.replace(CFG.allocator, rate_max=100.0))):
        with pytest.raises(ConfigError, match="read-only|read once"):
            stepper.set_config(cfg)
        assert stepper.live.pending is None


def test_the_readme_lists_what_the_config_dataclasses_mark_live():
    import importlib.util

    spec = importlib.util.spec_from_file_location("gen_config_docs", ROOT / "tools" / "gen_config_docs.py")
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    readme = (ROOT / "README.md").read_text()
    assert gen.readme_with_table(readme) == readme, "README's live-params table is out of date: run tools/gen_config_docs.py"
    assert "| `hlc` | `/hlc` | `c1`, `c2`, `ka`, `kb`" in readme


def test_replay_takes_the_live_changes_of_its_own_graphs_nodes_only(monkeypatch):
    """/rosout and /parameter_events stay global under a namespace: a bag of /rig_a may hold
    /rig_b's lines and events too, which must not be replayed."""
    from types import SimpleNamespace as NS

    from pbn import replay
    from pbn_hlc.config import HLCConfig
    from pbn_interfaces_py.live import applied_line

    def line(name, kb, ns):
        return NS(name=name, msg=applied_line("hlc", ns, HLCConfig(), HLCConfig(kb=kb)))

    def event(node, name):
        return NS(node=node, changed_parameters=[NS(name=name)])

    topics = {"/rosout": [line("rig_b.hlc", 9.0, 20), line("rig_a.hlc", 2.0, 30), line("rig_a.llc", 3.0, 10),
                          NS(name="rig_a.hlc", msg="an ordinary log line")],
              "/parameter_events": [event("/rig_a/hlc", "hlc.kb"), event("/rig_b/hlc", "hlc.kb"),
                                    event("/rig_a/hlc", "use_sim_time")]}
    monkeypatch.setattr(replay, "decoded", lambda bag, topic: [(0, m) for m in topics.get(topic, [])])
    bag = NS(namespace="/rig_a")
    assert replay.live_changes(bag) == [{"section": "hlc", "ns": 30, "values": {"kb": 2.0}}]
    assert replay.parameter_changes(bag) == 1
