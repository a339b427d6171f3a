"""`TipStateEstimator`: an error-state EKF of the needle tip on its own kinematics.

Nominal state (p, R, f), error state dx = (dp, dtheta, df) with R = R_hat Exp(dtheta); the
process model is eq. (1) driven by eq. (10) with the EFM, eq. (16) (`model`), the measurements
are 6-DOF or 5-DOF tracker poses (`measurement`), gated on their NIS (`gate`). Late
measurements are applied at their sample time from the `history` and the steps after it are
recomputed. Derivation and every choice: docs/derivation.md, "Tip-state estimation".

Use: reset(t0, p, R) from the first pose, then per control step predict(t, v1, delta) and, when
a tracker sample arrives, update(t_meas, p, R); or step(t, v1, delta, meas) for both.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from pbn_interfaces_py.errors import StateError
from pbn_interfaces_py.needle import NeedleParams

from . import gate, model, so3
from .config import EstimatorConfig
from .history import EPS_T, History, Record
from .measurement import INDEX, noise, residual
from .result import Counts, TipState, tip_state

_I8 = np.eye(model.N)


class TipStateEstimator:
    """Error-state EKF of the tip pose and the tissue disturbance f: reset(), predict(), update(), state()."""

    def __init__(self, cfg: EstimatorConfig, needle: NeedleParams):
        self.cfg = cfg
        self._efm = needle.efm
        self.dof = 5 if cfg.five_dof else 6
        self._idx = INDEX[self.dof]
        self._r = noise(self.dof, cfg.sigma_p_mm, cfg.sigma_theta_rad)
        self._threshold = gate.threshold(cfg.gate_probability, self.dof)
        self._q = model.process_noise(cfg.q_p, cfg.q_theta, cfg.q_f, 1.0)
        self._history = History(cfg.history)
        self._nis: deque[float] = deque(maxlen=cfg.nis_window)
        self._started = False
        self._clear()

    # ------------------------------------------------------------------ public API
    @property
    def initialised(self) -> bool:
        """True once reset() has given the filter a first pose."""
        return self._started

    def reset(self, t0: float, p_mm, R, f=(0.0, 0.0)) -> None:
        """Start at time t0 (s) from the pose (p_mm, R row-major) and disturbance f (1/mm).

        Initial 1-sigma: cfg.p0_*; if five_dof, R's roll is only a prior (cfg.p0_roll_rad)."""
        c = self.cfg
        sd = [c.p0_p_mm] * 3 + [c.p0_theta_rad] * 3 + [c.p0_f] * 2
        if c.five_dof:
            sd[3] = c.p0_roll_rad
        P0 = np.diag(np.square(sd))
        self._history.reset(Record(float(t0), _vector(p_mm, 3), _matrix(R), _vector(f, 2), P0, (0.0, 0.0, 0.0)))
        self._clear()
        self._started = True

    def predict(self, t: float, v1: float, delta) -> None:
        """Advance to time t (s) with the input (v1 mm/s, delta = (delta_y, delta_z)) held since
        the last call. A t not after the filter's time only sets the input."""
        self._require()
        self._u = (float(v1), float(delta[0]), float(delta[1]))
        self._accepted = None
        last = self._history.last
        if t > last.t + EPS_T:
            self._history.append(self._advance(last, float(t), self._u))
            self._predicts += 1

    def update(self, t_meas: float, p_mm, R) -> bool:
        """Apply the tracker pose (p_mm, R row-major; R's roll is ignored if five_dof) sampled at
        t_meas - cfg.latency. Returns whether it was accepted (not stale, inside the gate)."""
        self._require()
        z = (_vector(p_mm, 3), _matrix(R))
        j = self._place(float(t_meas) - self.cfg.latency)
        if j is None:
            self._counts = self._counts._replace(rejected_stale=self._counts.rejected_stale + 1)
            accepted = False
        else:
            accepted = self._gated_update(self._history[j], z)
            if accepted:
                self._replay(j + 1)
        self._accepted = accepted if self._accepted is None else (self._accepted and accepted)
        return accepted

    def step(self, t: float, v1: float, delta, meas=None) -> TipState | None:
        """predict(t, v1, delta), then update(*meas) if meas = (t_meas, p_mm, R) is given; state().

        Before any reset the first measurement initialises the filter; without one, None."""
        if not self._started:
            if meas is None:
                return None
            t_meas, p_mm, R = meas
            self.reset(float(t_meas) - self.cfg.latency, p_mm, R)
            self.predict(t, v1, delta)
            return self.state()
        self.predict(t, v1, delta)
        if meas is not None:
            self.update(*meas)
        return self.state()

    def state(self) -> TipState:
        """The filter at its current time, with v for the current input."""
        self._require()
        rec = self._history.last
        K = model.gain(self._efm, self._u)
        v1, dy, dz = self._u
        dv = np.diag([dy * v1, dz * v1])  # d v / d f, eq. (10)
        return tip_state(rec, model.commands(self._u, rec.f, K), dv, self._last_nis, self._accepted, self._counts)

    def log(self) -> dict:
        """Counters and the recent NIS values (with the fraction inside the 95 % chi-square band)."""
        nis = list(self._nis)
        return {"predicts": self._predicts, **self._counts._asdict(),
                "nis": nis, "nis_dof": self.dof, "nis_in_95": gate.fraction_in_band(nis, self.dof)}

    # ------------------------------------------------------------------ internals
    def _clear(self) -> None:
        self._u = (0.0, 0.0, 0.0)
        self._nis.clear()
        self._counts = Counts()
        self._last_nis: float | None = None
        self._accepted: bool | None = None
        self._predicts = 0

    def _require(self) -> None:
        if not self._started:
            raise StateError("the tip-state estimator has no pose yet: call reset(t0, p, R) "
                             "with the first tracker sample (or step() with a measurement)")

    def _advance(self, rec: Record, t: float, u: tuple[float, float, float]) -> Record:
        """The record after propagating rec to time t with input u held (eqs. 1, 10, 16)."""
        dt = t - rec.t
        omega = model.body_rates(u, rec.f, model.gain(self._efm, u))
        p, R, F = model.step(rec.p, rec.R, omega, u, dt)
        P = F @ rec.P @ F.T
        P.flat[::model.N + 1] += self._q * dt
        return Record(t, p, R, rec.f, P, u)

    def _place(self, ts: float) -> int | None:
        """Index of the record at sample time ts, inserting one between steps if needed;
        None if ts is older than the history. A ts after the filter's time advances it."""
        h = self._history
        if ts > h.last.t + EPS_T:
            h.append(self._advance(h.last, ts, self._u))
            return len(h) - 1
        j = h.locate(ts)
        if j is None:
            return None
        if ts > h[j].t + EPS_T:  # between records j and j+1: split step j+1 at ts
            h.insert(j + 1, self._advance(h[j], ts, h[j + 1].u))
            j += 1
        return j

    def _kalman(self, rec: Record, z) -> tuple[np.ndarray, np.ndarray, float]:
        """(gain W 8 x dof, residual nu, NIS) of measurement z at rec."""
        nu = residual(self.dof, rec.p, rec.R, z[0], z[1])
        PHt = rec.P[:, self._idx]
        S = PHt[self._idx]
        S[np.diag_indices(self.dof)] += self._r
        S_inv = np.linalg.inv(S)
        return PHt @ S_inv, nu, float(nu @ S_inv @ nu)

    def _gated_update(self, rec: Record, z) -> bool:
        W, nu, nis = self._kalman(rec, z)
        self._nis.append(nis)
        self._last_nis = nis
        if nis > self._threshold:
            self._counts = self._counts._replace(rejected_gate=self._counts.rejected_gate + 1)
            return False
        self._inject(rec, W, nu)
        rec.meas.append(z)
        self._counts = self._counts._replace(updates=self._counts.updates + 1)
        return True

    def _inject(self, rec: Record, W: np.ndarray, nu: np.ndarray) -> None:
        """Correct rec by dx = W nu (Joseph form), then reset the error to zero."""
        dx = W @ nu
        IKH = _I8.copy()
        IKH[:, self._idx] -= W
        P = IKH @ rec.P @ IKH.T + (W * self._r) @ W.T
        G = _I8.copy()
        G[3:6, 3:6] -= 0.5 * so3.skew(dx[3:6])  # the reset Jacobian of R_hat <- R_hat Exp(dtheta)
        P = G @ P @ G.T
        rec.P = 0.5 * (P + P.T)  # no asymmetry from rounding builds up over many updates
        rec.p = rec.p + dx[0:3]
        rec.R = rec.R @ so3.exp(dx[3:6])
        rec.f = rec.f + dx[6:8]

    def _replay(self, start: int) -> None:
        """Recompute records start.. from their predecessors, inputs and measurements."""
        h = self._history
        for k in range(start, len(h)):
            old = h[k]
            rec = self._advance(h[k - 1], old.t, old.u)
            for z in old.meas:
                W, nu, _ = self._kalman(rec, z)
                self._inject(rec, W, nu)
            rec.meas = old.meas
            h[k] = rec


def _vector(x, n: int) -> np.ndarray:
    v = np.array(x, dtype=float).reshape(n)
    if not math.isfinite(float(v.sum())):  # a NaN or inf anywhere makes the sum non-finite
        raise StateError(f"non-finite value in {list(v)}: the estimator needs finite poses")
    return v


def _matrix(R) -> np.ndarray:
    return _vector(R, 9).reshape(3, 3)
