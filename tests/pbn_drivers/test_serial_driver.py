"""The example serial driver against the simulated rig on a pty (no ROS, no hardware)."""

from __future__ import annotations

import time

import pytest

serial = pytest.importorskip("serial")

from pbn_interfaces_py.errors import ConfigError
from pbn_drivers.driver import DriverError, load_driver
from pbn_drivers.fake_rig import open_fake_rig
from pbn_drivers.serial_driver import SerialLineDriver

SPEC = "pbn_drivers.serial_driver:SerialLineDriver"


@pytest.fixture
def rig():
    dev, port = open_fake_rig(rate=10.0)
    yield dev, port
    dev.stop()


@pytest.fixture
def drv(rig):
    _, port = rig
    d = SerialLineDriver(port=port, timeout=0.1, retries=2)
    d.connect()
    yield d
    d.close()


def test_connect_checks_identity(drv):
    assert drv.device_version == "1.0"
    assert drv.read_positions() == (0.0, 0.0, 0.0, 0.0)


def test_wrong_identity_is_a_driver_error_naming_port_and_reply():
    dev, port = open_fake_rig(identity="OTHER-BOARD 2.1")
    try:
        d = SerialLineDriver(port=port, timeout=0.05, retries=1)
        with pytest.raises(DriverError) as exc:
            d.connect()
        assert port in str(exc.value) and "OTHER-BOARD 2.1" in str(exc.value)
        assert d._ser is None  # the port was released
    finally:
        dev.stop()


def test_silent_device_on_connect(rig):
    dev, port = rig
    dev.mute()
    with pytest.raises(DriverError, match="no PBN-RIG rig on .*nothing"):
        SerialLineDriver(port=port, timeout=0.05, retries=0).connect()


def test_targets_converge_at_the_device_rate(rig, drv):
    dev, _ = rig
    drv.enable()
    target = (3.0, -3.0, 1.0, 0.5)
    tw0 = time.monotonic()
    drv.write_targets(target)
    tw1 = time.monotonic()
    time.sleep(0.2)
    tr0 = time.monotonic()
    p = drv.read_positions()
    tr1 = time.monotonic()
    # the device stamped T in [tw0, tw1] and P? in [tr0, tr1]: bounds on the distance travelled
    lo, hi = 10.0 * (tr0 - tw1) - 1e-4, 10.0 * (tr1 - tw0) + 1e-4
    assert lo <= p[0] <= hi and lo <= -p[1] <= hi
    assert 1.9 <= p[0] < 3.0 and p[1] == -p[0]  # ~2 mm after 0.2 s (sleep never undershoots)
    assert p[2:] == (1.0, 0.5)  # short moves are done, no overshoot
    assert dev.targets == target
    time.sleep(0.15)
    assert drv.read_positions() == target


def test_stop_holds_positions(rig, drv):
    dev, _ = rig
    drv.enable()
    drv.set_insertion_speed(1.5)
    drv.write_targets((5.0, 5.0, 5.0, 5.0))
    time.sleep(0.05)
    drv.stop()
    p1 = drv.read_positions()
    assert 0.0 < p1[0] < 5.0
    time.sleep(0.1)
    assert drv.read_positions() == p1
    assert dev.insertion_speed == 0.0
    drv.disable()
    assert not dev.enabled


def test_insertion_speed_round_trip(rig, drv):
    dev, _ = rig
    drv.set_insertion_speed(1.25)
    assert dev.insertion_speed == 1.25
    drv.set_insertion_speed(0)
    assert dev.insertion_speed == 0.0
    assert dev.requests[-2:] == ["V 1.2500", "V 0.0000"]
    with pytest.raises(DriverError, match="v >= 0"):
        drv.set_insertion_speed(-1.0)


def test_device_error_carries_its_text(rig, drv):
    dev, _ = rig
    drv.enable()
    dev.inject_fault(11, "segment 2 over-current")
    with pytest.raises(DriverError, match="error 11: segment 2 over-current") as exc:
        drv.write_targets((1.0, 1.0, 1.0, 1.0))
    assert dev.requests.count("T 1.0000 1.0000 1.0000 1.0000") == 1  # ERR is not retried
    assert dev.targets == (0.0, 0.0, 0.0, 0.0)
    assert rig[1] in str(exc.value)
    drv.write_targets((1.0, 1.0, 1.0, 1.0))  # one-shot: the next request goes through
    assert dev.targets == (1.0, 1.0, 1.0, 1.0)


def test_device_refuses_targets_when_disabled(drv):
    with pytest.raises(DriverError, match="not enabled"):
        drv.write_targets((1.0, 0.0, 0.0, 0.0))


def test_muted_device_fails_after_retries(rig, drv):
    dev, _ = rig
    dev.mute()
    t0 = time.monotonic()
    with pytest.raises(DriverError, match="after 3 attempt"):
        drv.read_positions()
    elapsed = time.monotonic() - t0
    assert 0.3 <= elapsed <= 0.75  # (retries + 1) * timeout = 0.3 s, plus slack
    assert dev.requests.count("P?") == 3
    dev.mute(False)
    assert drv.read_positions() == (0.0, 0.0, 0.0, 0.0)  # recovers once the device answers


@pytest.mark.parametrize("hook", ["drop_replies", "garble_replies"])
def test_lost_or_garbled_reply_is_retried(rig, drv, hook):
    dev, _ = rig
    drv.enable()
    getattr(dev, hook)(1)
    drv.write_targets((0.5, 0.0, 0.0, 0.0))
    assert dev.requests.count("T 0.5000 0.0000 0.0000 0.0000") == 2
    getattr(dev, hook)(1)
    time.sleep(0.1)
    assert drv.read_positions() == (0.5, 0.0, 0.0, 0.0)


def test_non_finite_targets_are_refused_locally(rig, drv):
    dev, _ = rig
    drv.enable()
    n = len(dev.requests)
    with pytest.raises(DriverError, match="finite"):
        drv.write_targets((float("nan"), 0.0, 0.0, 0.0))
    assert len(dev.requests) == n


def test_load_driver(rig):
    _, port = rig
    d = load_driver(SPEC, {"port": port, "baud": "57600", "timeout": 0.1})
    assert isinstance(d, SerialLineDriver) and d.baud == 57600
    d.connect()
    d.enable()
    assert d.read_positions() == (0.0, 0.0, 0.0, 0.0)
    d.close()


def test_load_driver_bad_params():
    with pytest.raises(ConfigError, match="port"):
        load_driver(SPEC, {})  # port is required
    with pytest.raises(ConfigError, match="baud"):
        load_driver(SPEC, {"port": "/dev/ttyUSB0", "baud": "fast"})


def test_bad_port_names_the_port():
    d = load_driver(SPEC, {"port": "/dev/pbn-no-such-rig"})
    with pytest.raises(DriverError, match="/dev/pbn-no-such-rig.*dialout"):
        d.connect()


def test_close_releases_the_port(rig, drv):
    _, port = rig
    other = SerialLineDriver(port=port, timeout=0.1)
    with pytest.raises(DriverError, match="another process"):
        other.connect()  # opened exclusively
    drv.close()
    drv.close()  # idempotent
    with pytest.raises(DriverError, match="not connected"):
        drv.read_positions()
    other.connect()
    assert other.read_positions() == (0.0, 0.0, 0.0, 0.0)
    other.close()


def test_device_gone_is_a_driver_error(rig, drv):
    dev, _ = rig
    dev.stop()
    with pytest.raises(DriverError, match="unplugged"):
        drv.read_positions()
