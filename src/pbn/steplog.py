"""Control steps from their messages: the step topics' messages of one stamp make one log row.

The live monitor (`pbn run`) and the bag analysis (`pbn report`) both pair the messages of a
control step by their header stamp and turn them into the in-process loop's log columns
(pbn.loop.COLUMNS, plus pos_err/ang_err), so that `compute_metrics` and `write_figures` work on
all three alike.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.needle import project
from pbn_interfaces_py.rotations import euler_zyx
from pbn_ros import msgs

from .loop import COLUMNS

# row keys -> the topic whose message of that step they hold ("meas" only from bags: the measured
# pose, used for the tip path when there is no ground truth)
ROW_TOPICS = {"true": tp.TIP_POSE_TRUE, "err": tp.TRACKING_ERROR, "ref": tp.COMMAND_REF,
              "real": tp.REALISED_COMMAND, "joints": tp.JOINT_STATES, "meas": tp.TIP_POSE,
              "vt": tp.VIRTUAL_TARGET, "est": tp.TIP_STATE}
REQUIRED = ("true", "err", "ref", "real", "joints")  # a step's row needs these
LIVE_KEYS = (*REQUIRED, "vt", "est")  # what the live monitor pairs
LOG_COLUMNS = (*COLUMNS, "pos_err", "ang_err")  # the in-process loop's columns, plus the HLC's errors
_NAN = float("nan")


def rows_to_log(cfg, rows: dict[int, dict], require: tuple[str, ...] | frozenset[str] = REQUIRED,
                disturbance: bool = True) -> dict[str, np.ndarray]:
    """Log columns (as pbn.loop.COLUMNS, plus pos_err/ang_err) from messages paired by stamp.

    rows: {stamp ns: {key: message}} with the keys of ROW_TOPICS. A row is made for every stamp
    that has all the `require` keys (default: the five the live monitor pairs, i.e. only complete
    steps); any other key a row lacks becomes NaN in its columns. The tip path is the ground truth
    ("true") if the row has it, else the measured pose ("meas"). `disturbance`: fill f_y, f_z
    (dimensionless) from cfg.disturbance(t) (a simulation's model); False -> NaN (e.g. a rig).
    Units: t s, x/y/z mm, angles rad, commands rad/s, S mm, pos_err mm, ang_err rad.
    """
    need = set(require)
    stamps = sorted(s for s, d in rows.items() if d and need <= d.keys())
    out: dict[str, list] = {k: [] for k in LOG_COLUMNS}
    joint_stamps = sorted(s for s, d in rows.items() if "joints" in d)
    next_joints = {a: rows[b]["joints"] for a, b in itertools.pairwise(joint_stamps)}
    for ns in stamps:
        vals = _row(cfg, ns, rows[ns], next_joints, disturbance)
        for k in LOG_COLUMNS:
            out[k].append(vals[k])
    return {k: np.array(v, dtype=float) for k, v in out.items()}


def _row(cfg, ns: int, d: dict, next_joints: dict, disturbance: bool) -> dict[str, float]:
    """One log row (see rows_to_log) from the messages of one step; absent inputs -> NaN."""
    nd = cfg.needle
    t = ns * 1e-9
    vals = dict.fromkeys(LOG_COLUMNS, _NAN)
    vals["t"] = t
    pose = d.get("true", d.get("meas"))
    if pose is not None:
        p, R = msgs.read_pose(pose)
        vals.update(x=p[0], y=p[1], z=p[2])
        vals["phi"], vals["theta"], vals["psi"] = euler_zyx(R)
    if "true" in d and "vt" in d:  # the true tip against the virtual target (as `pbn simulate` measures)
        vals["pos_err"], vals["ang_err"] = _true_errors(pose, d["vt"])
    elif "err" in d:  # the HLC's own error (of the measured or estimated pose: a rig has no truth)
        r, Re = msgs.read_pose(d["err"])
        vals.update(pos_err=math.sqrt(sum(v * v for v in r)), ang_err=math.acos(max(-1.0, min(1.0, Re[0]))))
    if "est" in d:
        _estimate(vals, d.get("true"), d["est"])
    if "ref" in d:
        vy_ref, vz_ref = msgs.read_command(d["ref"])
        vals.update(vy_ref=vy_ref, vz_ref=vz_ref,
                    hlc_sat=float(math.hypot(vy_ref, vz_ref) >= nd.kmax * nd.v1 * (1 - 1e-9)))
    if "real" in d:
        vals["vy"], vals["vz"] = msgs.read_command(d["real"])
    if "joints" in d:
        # S realised for this step = the joint states of the next step (what the allocator sent)
        S = msgs.joint_positions_mm(next_joints.get(ns, d["joints"]))
        vals["dy"], vals["dz"] = project(S, nd.offset_ref)
        vals.update(S1=S[0], S2=S[1], S3=S[2], S4=S[3])
    if disturbance:
        vals["fy"], vals["fz"] = cfg.disturbance(t)
    return vals


def _estimate(vals: dict, true, est) -> None:
    """The estimate's realised commands and, against the truth, its position error and 1-sigma radius."""
    p_est, _, v = msgs.read_odometry(est)
    vals["vy_est"], vals["vz_est"] = v
    vals["est_sd"] = msgs.odometry_position_sd_mm(est)
    if true is not None:
        vals["est_err"] = math.dist(p_est, msgs.read_pose(true)[0])


def _true_errors(true, target) -> tuple[float, float]:
    """(|p_N - p_P| mm, angle between the tip's and the path's tangents rad) of two PoseStamped."""
    (p, R), (pp, Rp) = msgs.read_pose(true), msgs.read_pose(target)
    c = R[0] * Rp[0] + R[3] * Rp[3] + R[6] * Rp[6]  # x axes: columns 0
    return math.dist(p, pp), math.acos(max(-1.0, min(1.0, c)))


# The insertion's wall time: from the first to the last control step's /pbn/tracking_error (the
# HLC's output, in every graph and on a rig), by the publisher's source timestamps. The live
# monitor of `pbn run` and a bag read by `pbn report` see the same timestamps, so both give the
# same value; starting, connecting and stopping the graph are not in it.
WALL_TIME_KEY = "err"


def insertion_wall_time_s(publish_ns) -> float:
    """Seconds from the first to the last of these publish times (ns); NaN for fewer than two."""
    pub = list(publish_ns)
    return (max(pub) - min(pub)) * 1e-9 if len(pub) > 1 else float("nan")


def number(v: str):
    """A /diagnostics value as it was published: int, float, or the text."""
    try:
        return int(v)
    except ValueError:
        try:
            return float(v)
        except ValueError:
            return v
