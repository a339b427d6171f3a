"""tf2_msgs, built into the venv by tools/build_interfaces.py (tools/setup.sh): installed where
rclpy and the recorder look, up to date with the vendored definition, and working on DDS
between two processes."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from pbn_interfaces_py import topics as tp

ROOT = Path(__file__).resolve().parents[2]


def _build_module():
    spec = importlib.util.spec_from_file_location("build_interfaces", ROOT / "tools" / "build_interfaces.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules.setdefault(spec.name, mod)  # dataclasses look their module up there
    spec.loader.exec_module(sys.modules[spec.name])
    mod = sys.modules[spec.name]
    return mod


def test_the_built_package_is_installed_and_up_to_date():
    b = _build_module()
    venv = b.Venv.current()
    (pkg,) = [p for p in b.PACKAGES if p.name == "tf2_msgs"]
    assert b.up_to_date(venv, pkg), "run bash tools/setup.sh (tools/build_interfaces.py)"
    # the .msg a bag's schema is read from is the vendored one, verbatim
    installed = venv.share / "tf2_msgs" / "msg" / "TFMessage.msg"
    assert installed.read_bytes() == (ROOT / "interfaces" / "tf2_msgs" / "msg" / "TFMessage.msg").read_bytes()
    assert (ROOT / "interfaces" / "tf2_msgs" / "LICENSE").read_text().startswith("BSD 3-Clause License")


def test_the_stamp_follows_the_inputs(tmp_path, monkeypatch):
    """A changed definition is rebuilt: the digest covers the .msg files (and this script)."""
    b = _build_module()
    (pkg,) = b.PACKAGES
    before = b.input_digest(pkg)
    src = tmp_path / "tf2_msgs"
    (src / "msg").mkdir(parents=True)
    (src / "msg" / "TFMessage.msg").write_text("geometry_msgs/TransformStamped[] transforms\nint32 extra\n")
    monkeypatch.setattr(b, "INTERFACES", tmp_path)
    assert b.input_digest(pkg) != before


def test_a_missing_compiler_is_named(monkeypatch):
    b = _build_module()
    monkeypatch.setattr(b.shutil, "which", lambda name: None)
    with pytest.raises(b.BuildError, match="'gcc' not found on PATH"):
        b._tool("gcc")


def test_the_typesupport_and_the_schema_are_found():
    from rclpy.type_support import check_for_type_support

    from pbn_record.msgdefs import full_text, type_hash
    from pbn_ros import msgs

    cls = msgs.msg_class(tp.TF)
    check_for_type_support(cls)  # raises if the compiled typesupport does not load
    assert full_text(tp.TF.type).startswith("geometry_msgs/TransformStamped[] transforms\n")
    assert type_hash(tp.TF.type).startswith("RIHS01_")


PUB = textwrap.dedent("""
    import time, rclpy
    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs, tf
    from geometry_msgs.msg import PoseStamped
    rclpy.init()
    node = rclpy.create_node("tf_pub")
    pub = node.create_publisher(msgs.msg_class(tp.TF), tp.TF.name, msgs.qos(tp.TF))
    pose = msgs.fill_pose(PoseStamped(), (1.0, 2.0, 3.0), (1, 0, 0, 0, 1, 0, 0, 0, 1), 7_000_000_001)
    end = time.monotonic() + 30
    while time.monotonic() < end:
        pub.publish(tf.message(tf.from_pose(pose, tp.TIP_FRAME)))
        time.sleep(0.05)
""")
SUB = textwrap.dedent("""
    import time, rclpy
    from pbn_interfaces_py import topics as tp
    from pbn_ros import msgs
    rclpy.init()
    node = rclpy.create_node("tf_sub")
    got = []
    node.create_subscription(msgs.msg_class(tp.TF), tp.TF.name, got.append, msgs.qos(tp.TF))
    end = time.monotonic() + 25
    while not got and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.1)
    t = got[0].transforms[0]
    print(t.header.frame_id, t.child_frame_id, t.header.stamp.sec, t.header.stamp.nanosec,
          t.transform.translation.x, t.transform.translation.z, t.transform.rotation.w)
""")


def test_two_processes_exchange_a_tf_message(ros_domain):
    pub = subprocess.Popen([sys.executable, "-c", PUB], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        sub = subprocess.run([sys.executable, "-c", SUB], capture_output=True, text=True, timeout=60)
    finally:
        pub.kill()
        pub.wait()
    assert sub.returncode == 0, sub.stderr
    assert sub.stdout.split() == ["world", "tip", "7", "1", "0.001", "0.003", "1.0"]
