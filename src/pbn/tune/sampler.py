"""The optimisers a study can use (`sampler:` of the spec), all optuna samplers:

- "tpe" (default): optuna's TPESampler, multivariate (the gains interact); the first 10
  trials are random;
- "random": optuna's RandomSampler (a baseline to judge TPE by);
- "cma": CMA-ES of the `cma` package (pycma) through its ask/tell interface, wrapped as an
  optuna sampler here (optuna's own CmaEsSampler needs the `cmaes` package, which pbn does not
  install). The gains are searched in [0, 1] (log-scaled where log: true), starting at the base
  config's gains; the strategy is rebuilt on every trial by replaying the study's finished
  trials generation by generation (deterministic for a seed), so a resumed study continues it.

TPE and random are seeded with seed + the number of trials already in the study, so a resumed
study does not repeat the draws it made before the interrupt.
"""

from __future__ import annotations

import math
import warnings

import optuna

from .spec import Gain, TuneSpec


def distributions(gains: tuple[Gain, ...]) -> dict:
    """{gain key: optuna FloatDistribution}."""
    from optuna.distributions import FloatDistribution

    return {g.key: FloatDistribution(g.low, g.high, log=g.log) for g in gains}


def make_sampler(sp: TuneSpec, n_trials_done: int, start: dict):
    """The optuna sampler of the spec. `start`: the gains CMA-ES starts from (the base config's)."""
    if sp.sampler == "random":
        return optuna.samplers.RandomSampler(seed=sp.seed + n_trials_done)
    if sp.sampler == "cma":
        return CmaSampler(sp.gains, start, seed=sp.seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        return optuna.samplers.TPESampler(seed=sp.seed + n_trials_done, multivariate=True)


# ------------------------------------------------------------------ CMA-ES (pycma)
def _to_unit(g: Gain, v: float) -> float:
    if g.log:
        return (math.log(v) - math.log(g.low)) / (math.log(g.high) - math.log(g.low))
    return (v - g.low) / (g.high - g.low)


def _from_unit(g: Gain, u: float) -> float:
    u = min(1.0, max(0.0, float(u)))
    v = math.exp(math.log(g.low) + u * (math.log(g.high) - math.log(g.low))) if g.log else g.low + u * (g.high - g.low)
    return min(g.high, max(g.low, v))


class CmaSampler(optuna.samplers.BaseSampler):
    """CMA-ES (pycma's CMAEvolutionStrategy, ask/tell) as an optuna sampler; see the module."""

    def __init__(self, gains: tuple[Gain, ...], start: dict, *, seed: int = 0, sigma0: float = 0.25,
                 popsize: int | None = None):
        self.gains = gains
        self.x0 = [min(1.0, max(0.0, _to_unit(g, start.get(g.key, (g.low + g.high) / 2)))) for g in gains]
        self.seed, self.sigma0 = seed, sigma0
        self.popsize = popsize or 4 + int(3 * math.log(len(gains)))
        self._fallback = optuna.samplers.RandomSampler(seed=seed)

    def _strategy(self):
        import cma

        return cma.CMAEvolutionStrategy(self.x0, self.sigma0, {
            "seed": self.seed + 1,  # (pycma: 0 = seed from the clock)
            "bounds": [0.0, 1.0], "popsize": self.popsize, "verbose": -9})

    def infer_relative_search_space(self, study, trial) -> dict:
        return distributions(self.gains)

    def _own(self, study) -> list:
        """The finished trials this sampler proposed (not enqueued ones such as the baseline), in order."""
        from optuna.trial import TrialState

        done = study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,))
        own = [t for t in done if not t.user_attrs.get("baseline") and all(g.key in t.params for g in self.gains)]
        return sorted(own, key=lambda t: t.number)

    def sample_relative(self, study, trial, search_space: dict) -> dict:
        if not search_space:
            return {}
        es = self._strategy()
        own = self._own(study)
        pop = self.popsize
        for k in range(len(own) // pop):
            es.ask()  # (advances the strategy's random stream as it was when these were proposed)
            chunk = own[k * pop:(k + 1) * pop]
            es.tell([[_to_unit(g, t.params[g.key]) for g in self.gains] for t in chunk], [t.value for t in chunk])
        cand = es.ask()[len(own) % pop]
        return {g.key: _from_unit(g, u) for g, u in zip(self.gains, cand)}

    def sample_independent(self, study, trial, param_name, param_distribution):
        return self._fallback.sample_independent(study, trial, param_name, param_distribution)
