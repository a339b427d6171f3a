"""Adaptive low-level controller, eqs. (10)-(12).

What u drives (the paper leaves it open; see docs/derivation.md, "LLC"): the LLC's output is
the *rate* of the projected-offset command. Per channel i in (y, z),

    e = v - v_ref,  s = e' + Lambda e,  u = -kp e - kd e' + g(v)^T a_i           (rad/s^2)
    delta_cmd = delta_realised + u / (K v1) dt                                     (eq. 7 inverted)
    a_i' = -Gamma^-1 g(v) s_i                                                      (eq. 12)

K is the nominal gradient (the EFM mean, eq. 10) and delta_realised the projected offset the
segments actually reached (from /joint_states), so the command integrator never winds up
beyond what the rate-limited actuators did. Seen from u the command channel is
v' = (1 + f/K) u + f' delta v1 - ...: an integrator with an unknown gain and an additive
disturbance, which the RBF term learns as a function of v.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import LLCConfig
from .rbf import GaussianRBF


@dataclass(frozen=True)
class LLCObservation:
    """Inputs of one LLC step: references and estimates (rad/s), realised offsets (-)."""

    vy_ref: float
    vz_ref: float
    vy: float
    vz: float
    dy: float
    dz: float
    limited: bool = False  # the allocator could not realise the previous command


@dataclass(frozen=True)
class LLCCommand:
    """Projected-offset command (dimensionless, eq. 7) for the allocator."""

    dy: float
    dz: float


class AdaptiveLLC:
    """PD + RBF adaptive LLC as a plain object: reset(), step(obs, dt), log()."""

    def __init__(self, config: LLCConfig, k_nominal: float, v1: float):
        self.config = config
        self.k_nominal, self.v1 = float(k_nominal), float(v1)
        self.rbf = GaussianRBF(config.n_rbf, config.rbf_min, config.rbf_max, config.sigma)
        self._mu = self.rbf.centres[None, :]
        self._k = -0.5 / (config.sigma ** 2)
        self.adaptive = config.mode == "adaptive"
        self.reset()

    def reset(self) -> None:
        self._a = np.zeros((2, len(self.rbf)))
        self._e_prev: list[float] | None = None
        self._edot = [0.0, 0.0]
        self._log: dict = {}

    @property
    def weights(self) -> np.ndarray:
        """a_hat as a (2, m) array (row 0: y channel, row 1: z channel)."""
        return self._a.copy()

    def _g(self, v: float) -> np.ndarray:
        """RBF vector g(v), eq. (11)."""
        d = v - self._mu
        return np.exp(self._k * d * d)

    def step(self, obs: LLCObservation, dt: float) -> LLCCommand:
        """One control period of dt seconds."""
        c = self.config
        ey, ez = obs.vy - obs.vy_ref, obs.vz - obs.vz_ref
        ed = self._edot
        if self._e_prev is not None and dt > 0:
            alpha = dt / (c.deriv_tau + dt)
            ed[0] += alpha * ((ey - self._e_prev[0]) / dt - ed[0])
            ed[1] += alpha * ((ez - self._e_prev[1]) / dt - ed[1])
        self._e_prev = [ey, ez]
        sy, sz = ed[0] + c.lam * ey, ed[1] + c.lam * ez            # sliding surface
        uy = -c.kp * ey - c.kd * ed[0]
        uz = -c.kp * ez - c.kd * ed[1]
        adapt = self.adaptive and not (c.anti_windup and obs.limited)
        if self.adaptive:
            d = np.array(((obs.vy,), (obs.vz,))) - self._mu        # (2, m)
            G = np.exp(self._k * d * d)                              # Y, eq. (11)
            ya = (G * self._a).sum(axis=1)                           # Y a_hat
            uy += float(ya[0])
            uz += float(ya[1])
            if adapt:                                                # eq. (12)
                self._a -= (dt / c.gamma) * np.array(((sy,), (sz,))) * G
        scale = dt / (self.k_nominal * self.v1)
        cmd = LLCCommand(obs.dy + uy * scale, obs.dz + uz * scale)
        self._log = {"e_y": ey, "e_z": ez, "edot_y": ed[0], "edot_z": ed[1],
                     "s_y": sy, "s_z": sz, "u_y": uy, "u_z": uz, "adapting": adapt}
        return cmd

    def log(self) -> dict:
        return dict(self._log)
