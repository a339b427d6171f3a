"""Sensor transform -> world tip pose (closed forms), the message round trip, bad frames, config, 5-DOF roll."""

import math

import numpy as np
import pytest

from pbn_ros import msgs
from pbn_interfaces_py.errors import ConfigError
from pbn_interfaces_py.schema import build
from pbn_tracking.config import IDENTITY16, TrackerSourceConfig
from pbn_tracking.convert import BadFrame, TipConverter, rotation_deg
from pbn_tracking.five_dof import RollTransport


def T_of(R=np.eye(3), t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def flat(T):
    return tuple(float(v) for v in np.asarray(T).reshape(16))


def conv(**kw):
    return TipConverter(TrackerSourceConfig(**kw))


def test_identity():
    p, R = conv().convert(np.eye(4))
    assert p == (0.0, 0.0, 0.0)
    assert np.allclose(R, np.eye(3).reshape(9), atol=1e-15)


def test_pure_translation():
    p, R = conv().convert(T_of(t=(10.0, -2.5, 300.0)))
    assert p == pytest.approx((10.0, -2.5, 300.0), abs=1e-12)
    assert np.allclose(R, np.eye(3).reshape(9), atol=1e-15)


@pytest.mark.parametrize("axis,expected", [
    ("x", [[1, 0, 0], [0, 0, -1], [0, 1, 0]]),
    ("y", [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]),
    ("z", [[0, -1, 0], [1, 0, 0], [0, 0, 1]]),
])
def test_90_degree_rotations(axis, expected):
    p, R = conv().convert(rotation_deg(axis, 90.0))
    assert np.allclose(np.reshape(R, (3, 3)), expected, atol=1e-12)


def test_registration_and_tip_offset_compose():
    # tracker frame = world rotated 90 deg about z and shifted (100, 0, 0) mm; the tip 5 mm along the sensor x
    reg = rotation_deg("z", 90.0)
    reg[:3, 3] = (100.0, 0.0, 0.0)
    c = conv(registration=flat(reg), tip_offset=flat(T_of(t=(5.0, 0.0, 0.0))))
    sensor = rotation_deg("x", 90.0)
    sensor[:3, 3] = (10.0, 2.0, -3.0)
    p, R = c.convert(sensor)
    # sensor x axis is tracker x; tip at tracker (15, 2, -3); world = Rz90 (15, 2, -3) + (100, 0, 0)
    assert p == pytest.approx((100.0 - 2.0, 15.0, -3.0), abs=1e-12)
    assert np.allclose(np.reshape(R, (3, 3)), rotation_deg("z", 90)[:3, :3] @ rotation_deg("x", 90)[:3, :3],
                       atol=1e-12)


def test_message_round_trip_in_metres():
    from geometry_msgs.msg import PoseStamped

    reg = T_of(t=(1.0, 2.0, 3.0))
    p, R = conv(registration=flat(reg)).convert(rotation_deg("y", 90.0))
    msg = msgs.fill_pose(PoseStamped(), p, R, 1_500_000_000)
    assert (msg.pose.position.x, msg.pose.position.y, msg.pose.position.z) == pytest.approx((0.001, 0.002, 0.003),
                                                                                           abs=1e-15)
    assert msg.header.frame_id == "world" and msgs.stamp_to_ns(msg.header.stamp) == 1_500_000_000
    q = msg.pose.orientation
    assert math.isclose(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0, abs_tol=1e-12)
    p2, R2 = msgs.read_pose(msg)
    assert p2 == pytest.approx(p, abs=1e-12) and np.allclose(R2, R, atol=1e-12)


def test_float32_rotation_is_projected_to_a_rotation():
    T = np.asarray(rotation_deg("z", 33.0), dtype=np.float32).astype(float)
    _, R = conv().convert(T)
    R = np.reshape(R, (3, 3))
    assert np.abs(R.T @ R - np.eye(3)).max() < 1e-14 and np.allclose(R, T[:3, :3], atol=1e-7)


@pytest.mark.parametrize("bad,reason", [
    (np.diag([1.0, 1.0, 1.1, 1.0]), "not_rigid"),           # scaled
    (np.diag([1.0, 1.0, -1.0, 1.0]), "not_rigid"),          # reflection
    (np.array([[1, 0.01, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], float), "not_rigid"),  # sheared
    (T_of(t=(math.nan, 0.0, 0.0)), "nan"),
    (np.where(np.eye(4) > 0, math.inf, 0.0), "nan"),
])
def test_bad_frames_are_rejected(bad, reason):
    with pytest.raises(BadFrame) as e:
        conv().convert(bad)
    assert e.value.reason == reason


def test_config_validation():
    with pytest.raises(ConfigError, match="registration"):
        build(TrackerSourceConfig, {"registration": [2.0] + list(IDENTITY16[1:])}, "tracking")
    with pytest.raises(ConfigError, match="16"):
        build(TrackerSourceConfig, {"tip_offset": [1.0, 0.0]}, "tracking")
    with pytest.raises(ConfigError, match="translation must lie on sensor_axis"):
        build(TrackerSourceConfig, {"five_dof": True, "tip_offset": list(flat(T_of(rotation_deg("y", -90)[:3, :3], (1, 0, 0))))},
              "tracking")
    with pytest.raises(ConfigError, match="x axis onto sensor_axis"):
        build(TrackerSourceConfig, {"five_dof": True}, "tracking")  # identity maps tip x onto sensor x, not z


# ------------------------------------------------------------------ 5-DOF
def five_dof_cfg(offset_mm=4.0):
    # NDI 5-DOF: coil along sensor z; tip frame: x = sensor z, y = sensor x, z = sensor y; tip offset_mm along the coil
    Rst = np.column_stack(((0, 0, 1), (1, 0, 0), (0, 1, 0))).astype(float)
    return TrackerSourceConfig(five_dof=True, tip_offset=flat(T_of(Rst, (0.0, 0.0, offset_mm))))


def test_five_dof_ignores_the_roll_about_the_coil():
    c1, c2 = TipConverter(five_dof_cfg()), TipConverter(five_dof_cfg())
    base = rotation_deg("z", 20.0) @ rotation_deg("y", 80.0)
    base[:3, 3] = (5.0, 6.0, 7.0)
    p1, R1 = c1.convert(base)
    p2, R2 = c2.convert(base @ rotation_deg("z", 70.0))  # same coil axis, another (meaningless) roll
    assert p1 == pytest.approx(p2, abs=1e-12) and np.allclose(R1, R2, atol=1e-12)
    axis = base[:3, 2]
    assert np.allclose(np.reshape(R1, (3, 3))[:, 0], axis, atol=1e-12)
    assert p1 == pytest.approx(tuple(base[:3, 3] + 4.0 * axis), abs=1e-12)
    # the first frame's y axis is the roll reference (+y) projected orthogonal to the axis
    y = np.array([0.0, 1.0, 0.0]) - axis[1] * axis
    assert np.allclose(np.reshape(R1, (3, 3))[:, 1], y / np.linalg.norm(y), atol=1e-12)


def _no_spin_trajectory(n=2000, dt=0.02, wy=0.004, wz=-0.006, R0=np.eye(3)):
    """Orientations with body rates (0, wy(t), wz(t)) (omega_x = 0, as eq. 1), exact per step."""
    from scipy.spatial.transform import Rotation

    Rs, R = [], R0.copy()
    for k in range(n):
        Rs.append(R.copy())
        w = np.array([0.0, wy * (1 + math.sin(0.01 * k)), wz * math.cos(0.013 * k)]) * 20  # up to ~0.1 rad/s
        R = R @ Rotation.from_rotvec(w * dt).as_matrix()
    return Rs


def test_roll_transport_reproduces_a_no_spin_frame():
    Rs = _no_spin_trajectory()
    rt = RollTransport((0.0, 1.0, 0.0))
    err = max(np.abs(rt.frame(R[:, 0]) - R).max() for R in Rs)
    total = max(math.acos(max(-1.0, min(1.0, R[0, 0]))) for R in Rs)
    assert total > 0.5  # the needle axis really turned (rad)
    assert err < 2e-5  # transport of the sampled axis = the true frame (O(w^2 dt^2) per step)


def test_roll_drift_from_axis_noise_is_small():
    rng = np.random.default_rng(1)
    rt = RollTransport()
    sigma, n = 5e-3, 6000  # 0.3 deg axis noise, 2 min at 50 Hz, needle held still along +x
    for _ in range(n):
        rt.frame(np.array([1.0, 0.0, 0.0]) + np.r_[0.0, rng.normal(0, sigma, 2)])
    Rc = rt.frame(np.array([1.0, 0.0, 0.0]))
    roll = math.atan2(Rc[2, 1], Rc[1, 1])
    assert abs(roll) < 1e-3


def test_five_dof_rejects_axis_flip_and_reference_on_axis():
    rt = RollTransport((1.0, 0.0, 0.0))
    with pytest.raises(BadFrame, match="roll_reference"):
        rt.frame((1.0, 0.0, 0.0))
    rt.frame((0.0, 0.0, 1.0))
    with pytest.raises(BadFrame, match="axis_flip"):
        rt.frame((0.0, 0.0, -1.0))
