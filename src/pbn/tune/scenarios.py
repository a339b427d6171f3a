"""A tune's scenarios and a trial's run configs: the scenarios are a sweep's random samples
(pbn.sweep.plan: the base config + `fixed` + one draw of `scenarios.params` each, drawn once with
`scenarios.seed`), the SAME for every trial (common random numbers); a trial's configs are its
gains applied on top of each scenario's config (pbn.sweep.plan.apply: dotted keys, relative
factors of the base config's value). With `gain_jitter` j > 0 every scenario also holds one factor
per gain, uniform in [1 - j, 1 + j] and drawn once with the scenarios, that multiplies the
trial's value: the objective then scores the gains' neighbourhood, not one point (margin).
"""

from __future__ import annotations

import copy
import random
from dataclasses import dataclass, replace

from pbn_interfaces_py.errors import ConfigError

from ..sweep.plan import PlannedRun, apply, fixed_base, get_key, iter_plan, validate_config
from ..sweep.spec import Success, SweepSpec
from .spec import Gain, TuneSpec


@dataclass(frozen=True)
class Scenarios:
    base: dict                      # the base config with `fixed` (plain data)
    runs: tuple[PlannedRun, ...]    # one per scenario: its params (column -> value) and config
    seed: int
    jitter: tuple[dict, ...] = ()   # one {gain key: factor} per scenario (gain_jitter), or none

    @property
    def ids(self) -> list[str]:
        return [r.run_id for r in self.runs]

    def __len__(self) -> int:
        return len(self.runs)


def draw(base_cfg, sp: TuneSpec, *, n: int | None = None, seed: int | None = None) -> Scenarios:
    """The scenarios (n and seed default to the spec's): every one a valid run config, else
    ConfigError naming `scenarios.params` and the scenario."""
    seed = sp.scenario_seed if seed is None else seed
    sw = SweepSpec(sp.fixed, (), sp.scenarios, sp.n if n is None else n, seed, Success(below=0.0), "record")
    runs = []
    try:
        for pr, err in iter_plan(base_cfg, sw):
            if err is not None:
                shown = ", ".join(f"{k} = {v:.6g}" if isinstance(v, float) else f"{k} = {v}" for k, v in pr.params.items())
                raise ConfigError("scenarios.params", None, f"distributions whose every draw is a valid run config; "
                                  f"scenario {len(runs)} ({shown}) is not: {err}")
            runs.append(pr)
    except ConfigError as exc:
        if exc.key.startswith("random."):  # (iter_plan names its own spec's keys)
            raise ConfigError("scenarios." + exc.key[len("random."):], exc.value, exc.allowed) from exc
        raise
    return Scenarios(fixed_base(base_cfg, sw), tuple(runs), seed, _jitter(sp, len(runs), seed))


def _jitter(sp: TuneSpec, n: int, seed: int) -> tuple[dict, ...]:
    """Per scenario, a factor in [1 - j, 1 + j] for each gain (seeded apart from the scenarios' draws)."""
    j = sp.gain_jitter
    if j <= 0:
        return ()
    rnd = random.Random(f"pbn-tune-jitter-{seed}")
    return tuple({g.key: rnd.uniform(1.0 - j, 1.0 + j) for g in sp.gains} for _ in range(n))


def with_gains(scen: Scenarios, gains: tuple[Gain, ...], values: dict) -> list[dict]:
    """The run configs of a trial: `values` (gain key -> value, a factor if relative) applied on
    top of every scenario's config (relative to the base config's value)."""
    out = []
    for i, r in enumerate(scen.runs):
        c = copy.deepcopy(r.config)
        jit = scen.jitter[i] if scen.jitter else {}
        for g in gains:
            apply(c, g.key, float(values[g.key]) * jit.get(g.key, 1.0), g.relative, f"gains.{g.key}", scen.base)
        out.append(c)
    return out


def base_values(scen: Scenarios, gains: tuple[Gain, ...]) -> dict:
    """The base config's gains (1.0 for a relative gain); ConfigError naming gains.KEY for a key
    the config does not have or a value that is not a number."""
    out = {}
    for g in gains:
        where = f"gains.{g.key}"
        try:
            v = get_key(scen.base, g.key)
        except (KeyError, IndexError, TypeError):
            apply(copy.deepcopy(scen.base), g.key, g.low, False, where, scen.base)  # raises, naming the known keys
            raise ConfigError(where, None, "a dotted key of the run configuration") from None
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise ConfigError(where, v, "a numeric config value (a gain)")
        out[g.key] = 1.0 if g.relative else float(v)
    return out


def check_gains(base_cfg, scen: Scenarios, gains: tuple[Gain, ...]) -> None:
    """Each gain's low and high, the others at the base config's values, makes a valid run
    config (a key the config lacks, a range the config does not allow): else ConfigError naming
    gains.KEY.low/high."""
    base = base_values(scen, gains)
    for g in gains:
        for end in ("low", "high"):
            vals = {**base, g.key: getattr(g, end)}
            where = f"gains.{g.key}.{end}"
            try:
                c = with_gains(replace(scen, runs=scen.runs[:1]), gains, vals)[0]
                validate_config(c, base_cfg)
            except ConfigError as exc:
                if exc.key.startswith("gains."):
                    raise ConfigError(f"gains.{g.key}", exc.value, exc.allowed) from exc
                raise ConfigError(where, getattr(g, end), f"a value the run config allows with the other gains "
                                  f"at the base config's: {exc}") from exc
