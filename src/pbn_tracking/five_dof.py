"""The roll of a 5-DOF sensor: propagated with no spin (omega_x = 0) from a reference at the first sample.

What the controllers use of the orientation (evidence in the code):

* HLC (`pbn_hlc/hlc.py`, `_errors`): the full R_e = R_P^T R_N. theta_e, psi_e come from the
  needle axis (column 0 of R_N) alone, but phi_e = atan2(e21, e22) is the roll, and the commands
  are resolved on the tip's y and z axes: v_z, v_y = omega_e rotated by Rot(phi_e) plus
  R_N[:,1] . omega_P and R_N[:,2] . omega_P (columns 1, 2 of R). So the HLC needs the roll.
* LLC (`pbn_llc/estimator.py`): the realised (v_y, v_z) are the body rates omega_z, omega_y of
  R_a^T R_b between samples; they are body-frame quantities, so they need the roll too.
* Allocator / plant: v_y, v_z (and delta_pr) act in the needle body frame: the segments are fixed
  to the needle, so "the tip's y axis" is a physical direction of the segment geometry.

What a 5-DOF coil measures: its position and its axis (the needle axis x_N), not the roll about
it. What determines the roll anyway: the needle does not spin. The model has omega_x = 0 (eq. 1,
docs/derivation.md Decision 2: {N} is a rotation-minimising frame) and the pbn actuator has no
rotation stage; steering is by segment offsets only. A frame with omega_x = 0 is fixed by its
axis curve and its initial roll: between samples it turns by the minimal rotation taking the
previous axis to the new one (parallel transport). `RollTransport` does exactly that, from the
configured `tracking.roll_reference` at the first sample (the tip y axis there is the reference
projected orthogonal to the axis; the default +y is the path start's N1).

What is lost, honestly:
* the initial roll must be known from the mounting (the paper's initial phi_e = 0.02 rad is
  exactly what a 5-DOF sensor cannot see); a roll error d rotates every steering command by d
  about the needle axis (the same error enters the LLC's estimate and output, so the LLC is
  consistent in itself, but the segments steer in a plane d away from the commanded one);
* any real twist of the needle (torsional wind-up from tissue friction) is invisible;
* tracker noise on the axis adds roll drift (the holonomy of the jittering axis: ~ sigma^2 per
  sample with random sign, i.e. a random walk of ~ sigma^2 sqrt(n)/2, below 1e-3 rad over a
  2-minute insertion at 50 Hz with sigma = 5e-3 rad; a test checks it);
* across a dropout the axis is transported in one step (the best estimate with omega_x = 0).
With a correct initial roll and no twist the transported frame equals the 6-DOF frame (a test
checks it on a curved trajectory with omega_x = 0), so the controllers get what they need.
"""

from __future__ import annotations

import numpy as np


class BadFrame(ValueError):
    """A sensor frame that must not become a pose (reason in .reason: nan, not_rigid, axis_flip, ...)."""

    def __init__(self, reason: str, detail: str = ""):
        self.reason = reason
        super().__init__(f"{reason}: {detail}" if detail else reason)


class RollTransport:
    """Tip rotation (columns x, y, z) from a sequence of needle axes, with omega_x = 0."""

    def __init__(self, roll_reference=(0.0, 1.0, 0.0)):
        r = np.asarray(roll_reference, float)
        self.reference = r / np.linalg.norm(r)
        self.reset()

    def reset(self) -> None:
        """Start again from the reference at the next sample."""
        self._x = self._y = None

    def frame(self, x) -> np.ndarray:
        """The 3x3 rotation whose first column is the (normalised) axis x."""
        x = np.asarray(x, float)
        x = x / np.linalg.norm(x)
        if self._x is None:
            y = self.reference - (self.reference @ x) * x
            if np.linalg.norm(y) < 1e-3:
                raise BadFrame("roll_reference", f"tracking.roll_reference {self.reference.tolist()} is parallel to "
                                                 f"the needle axis {x.tolist()}")
        else:
            a, y = self._x, self._y
            v = np.cross(a, x)
            c = float(a @ x)
            if c < -0.5:  # more than 120 deg between two samples: not a needle
                raise BadFrame("axis_flip", f"needle axis turned {np.degrees(np.arccos(c)):.0f} deg between samples")
            y = y + np.cross(v, y) + np.cross(v, np.cross(v, y)) / (1.0 + c)  # Rodrigues, minimal rotation a -> x
            y = y - (y @ x) * x
        y = y / np.linalg.norm(y)
        self._x, self._y = x, y
        return np.column_stack((x, y, np.cross(x, y)))
