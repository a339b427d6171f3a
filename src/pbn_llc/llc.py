"""Adaptive low-level controller, eqs. (10)-(15), in the readings of docs/derivation.md ("LLC").

Per channel i in (y, z), with K the nominal gradient (the EFM mean, eq. 10) and delta_realised
the projected offset the segments actually reached (from /joint_states):

    e = v - v_ref,  s = e' + Lambda e,  u = -kp e - kd e' + Y a_hat                       (u_v of Sec. II-C)
    a_hat' = -Gamma^-1 Y^T s  (gamma_reading inverse, eq. 12 as printed)
           = -Gamma Y^T s     (gamma_reading gain, the law that makes eq. 14 give eq. 15)

What u drives (the paper leaves it open), `form`:
- rate (u in rad/s^2): delta_cmd = delta_realised + u / (K v1) dt (eq. 7 inverted). Seen from u
  the channel is v' = (1 + f/K) u + f' delta v1: an integrator with an unknown gain and an
  additive disturbance.
- slotine_li (u in rad/s^3): a command-rate state r with r' = u / (K v1) and
  delta_cmd = delta_realised + r dt, so v'' = (1 + f/K) u + ...: the second-order channel of the
  Slotine-Li construction behind eqs. (13)-(15). While the allocator limits, r restarts from the
  rate the segments realised (back-calculation: r never runs ahead of the actuator).

The regressor Y (eq. 11), `rbf_layout`: rows = blockdiag(g(v_y)^T, g(v_z)^T) with 1-D kernels;
grid = blockdiag(g(v)^T, g(v)^T) with kernels on a 2-D grid over v = (v_y, v_z). The update's
guard, `adaptation_guard`: freeze (none while the allocator limits), off, or projection (each
weight clipped to [-a_max, a_max] after the update).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pbn_interfaces_py.live import check_live

from .config import LLCConfig
from .rbf import GaussianRBF, GaussianRBFGrid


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
        c = self.config = config
        self.k_nominal, self.v1 = float(k_nominal), float(v1)
        self.grid = c.rbf_layout == "grid"
        if self.grid:
            self.rbf = GaussianRBFGrid(c.n_rbf_grid, c.rbf_min, c.rbf_max, c.sigma)
            self._mu = self.rbf.centres.T[:, None, :]                 # (2, 1, n^2)
        else:
            self.rbf = GaussianRBF(c.n_rbf, c.rbf_min, c.rbf_max, c.sigma)
            self._mu = self.rbf.centres[None, :]                     # (1, m)
        self._k = -0.5 / (c.sigma ** 2)
        self.adaptive = c.mode == "adaptive"
        self.guard = c.guard
        self.slotine = c.form == "slotine_li"
        self.reset()

    def set_config(self, config: LLCConfig) -> None:
        """New gains from the next step on; the adaptive weights, the derivative filter's and
        the rate state's values are kept. Only live fields (pbn_interfaces_py.live: kp, kd,
        gamma, lam, deriv_tau, all read at every step) may differ: a ConfigError names a
        read-only one."""
        check_live("llc", self.config, config)
        self.config = config

    def reset(self) -> None:
        self._a = np.zeros((2, len(self.rbf)))
        self._e_prev: list[float] | None = None
        self._edot = [0.0, 0.0]
        self._r = [0.0, 0.0]                        # slotine_li: the command-rate state (1/s)
        self._d_prev: tuple[float, float] | None = None
        self._log: dict = {}

    @property
    def weights(self) -> np.ndarray:
        """a_hat as a (2, m) array (row 0: y channel, row 1: z channel)."""
        return self._a.copy()

    def _g(self, v: float) -> np.ndarray:
        """RBF vector g(v) of the rows layout, eq. (11)."""
        d = v - self._mu
        return np.exp(self._k * d * d)

    def regressor(self, vy: float, vz: float) -> np.ndarray:
        """The non-zero blocks of Y (eq. 11): (2, m) for rows (g(v_y); g(v_z)), (1, n^2) for the
        grid (the one g(v), shared by both channels)."""
        if self.grid:
            d = np.array(((vy,), (vz,)))[:, :, None] - self._mu     # (2, 1, n^2)
            return np.exp(self._k * (d[0] * d[0] + d[1] * d[1]))
        d = np.array(((vy,), (vz,))) - self._mu                        # (2, m)
        return np.exp(self._k * d * d)

    def _errors(self, obs: LLCObservation, dt: float) -> tuple[float, float, list[float]]:
        """e = v - v_ref and e' (first-order low-passed finite difference, time constant deriv_tau)."""
        ey, ez = obs.vy - obs.vy_ref, obs.vz - obs.vz_ref
        ed = self._edot
        if self._e_prev is not None and dt > 0:
            alpha = dt / (self.config.deriv_tau + dt)
            ed[0] += alpha * ((ey - self._e_prev[0]) / dt - ed[0])
            ed[1] += alpha * ((ez - self._e_prev[1]) / dt - ed[1])
        self._e_prev = [ey, ez]
        return ey, ez, ed

    def _adapt(self, G: np.ndarray, sy: float, sz: float, dt: float) -> None:
        """Eq. (12), Euler step: a_hat -= rate Y^T s, rate = dt/gamma (inverse) or dt gamma (gain);
        with the projection guard each weight is then clipped to [-a_max, a_max]."""
        c = self.config
        rate = dt / c.gamma if c.gamma_reading == "inverse" else dt * c.gamma
        self._a -= rate * np.array(((sy,), (sz,))) * G
        if self.guard == "projection":
            np.clip(self._a, -c.a_max, c.a_max, out=self._a)

    def _command(self, obs: LLCObservation, uy: float, uz: float, dt: float) -> LLCCommand:
        """delta_cmd from u: its rate (form rate) or, through the rate state r, its acceleration."""
        scale = dt / (self.k_nominal * self.v1)
        if not self.slotine:
            return LLCCommand(obs.dy + uy * scale, obs.dz + uz * scale)
        r = self._r
        if obs.limited and self._d_prev is not None and dt > 0:   # back-calculation: the realised rate
            r = [(obs.dy - self._d_prev[0]) / dt, (obs.dz - self._d_prev[1]) / dt]
        self._r = [r[0] + uy * scale, r[1] + uz * scale]
        self._d_prev = (obs.dy, obs.dz)
        return LLCCommand(obs.dy + self._r[0] * dt, obs.dz + self._r[1] * dt)

    def step(self, obs: LLCObservation, dt: float) -> LLCCommand:
        """One control period of dt seconds."""
        c = self.config
        ey, ez, ed = self._errors(obs, dt)
        sy, sz = ed[0] + c.lam * ey, ed[1] + c.lam * ez            # sliding surface
        uy = -c.kp * ey - c.kd * ed[0]
        uz = -c.kp * ez - c.kd * ed[1]
        adapt = self.adaptive and not (self.guard == "freeze" and obs.limited)
        if self.adaptive:
            G = self.regressor(obs.vy, obs.vz)
            ya = (G * self._a).sum(axis=1)                           # Y a_hat
            uy += float(ya[0])
            uz += float(ya[1])
            if adapt:
                self._adapt(G, sy, sz, dt)
        cmd = self._command(obs, uy, uz, dt)
        self._log = {"e_y": ey, "e_z": ez, "edot_y": ed[0], "edot_z": ed[1],
                     "s_y": sy, "s_z": sz, "u_y": uy, "u_z": uz, "adapting": adapt}
        if self.slotine:
            self._log.update(r_y=self._r[0], r_z=self._r[1])
        return cmd

    def log(self) -> dict:
        return dict(self._log)
