"""Example driver: a rig on a serial port (USB-serial, RS-232/485) speaking a small ASCII line protocol.

This is the file a lab copies and adapts to its own controller board. It is deliberately small:
one request, one reply, every command acknowledged, retried on silence or garbage, and every
fault turned into a `DriverError` whose message says what to check. `pbn_drivers.fake_rig` simulates
the device side on a pseudo-terminal, so this driver (and your adaptation of it) can be tested
without hardware: `tests/pbn_sim/test_serial_driver.py`.

Protocol (ASCII, one request line -> one reply line, lines end with "\\n"; the device should accept
"\\r\\n" too). Numbers are decimal mm or mm/s, sent with 4 decimals:

    | request                 | reply                    | meaning                                    |
    |-------------------------|--------------------------|--------------------------------------------|
    | `ID?`                   | `PBN-RIG <version>`      | identity, checked on connect               |
    | `EN`                    | `OK`                     | enable the axes (segments stay put)        |
    | `DIS`                   | `OK`                     | disable the axes                           |
    | `STOP`                  | `OK`                     | insertion speed 0, hold segments where now |
    | `T <s1> <s2> <s3> <s4>` | `OK`                     | segment position targets, mm               |
    | `V <v>`                 | `OK`                     | insertion speed, mm/s (>= 0)               |
    | `P?`                    | `P <s1> <s2> <s3> <s4>`  | measured segment offsets, mm               |
    | any request, on fault   | `ERR <code> <text>`      | refused / fault: DriverError with <text>   |

Device error codes used by the simulator (a real board may define more): 1 unknown command,
2 bad arguments, 3 axes not enabled, 4 target out of travel, >= 10 hardware faults.

Robustness rules:
  * before each request the driver discards stale input (`reset_input_buffer`), so a late reply
    to an earlier request is never taken for the answer to this one;
  * a missing reply (nothing within `timeout`) or a garbled one (not the expected form) is
    retried `retries` times by re-sending the request, then DriverError. All commands are
    idempotent (absolute targets, absolute speed), so a repeated request is harmless;
  * `ERR` is a definite answer from the device: no retry, DriverError at once;
  * the port is opened exclusively (a second node on the same port fails with a clear message).
A request therefore blocks at most about (retries + 1) * timeout.

Parameters (the node's `driver.*` ROS parameters):
  port (str, required) e.g. /dev/ttyUSB0, /dev/ttyACM0, /dev/serial/by-id/...;
  baud (int, 115200); timeout (s, 0.2, per attempt); retries (int, 2);
  identity (str, "PBN-RIG": the first word of the `ID?` reply).

How to adapt to your controller:
  * another ASCII protocol: change the strings in the methods below (each method is one
    request) and the `expect` prefix of its reply; keep `_request` as it is.
  * another baud rate / framing: pass `-p driver.baud:=57600`; for parity, stop bits or
    hardware flow control add them to the `serial.Serial(...)` call in `connect()`.
  * other units (steps, counts, degrees): convert in `write_targets` / `read_positions` only;
    the rest of pbn works in mm and mm/s.
  * a binary protocol: replace `_request` by one that packs a frame (`struct.pack`, a length
    and a CRC), writes it and reads a fixed-size reply with `self._ser.read(n)`; keep the
    retry loop and the error messages.
  * a CAN bus: replace `serial` by `python-can` (`can.Bus(channel=..., interface="socketcan")`),
    one message per command, `bus.recv(timeout)` for the acknowledgement; same retry logic.
  * a vendor SDK: call the SDK in each method and wrap its exceptions in DriverError.
"""

from __future__ import annotations

import math

import serial

from pbn_interfaces_py.errors import ConfigError

from .driver import ActuatorDriver, DriverError, Offsets

try:  # on POSIX, pyserial lets termios.error (not an OSError) escape when the device vanishes
    from termios import error as _TermiosError
except ImportError:  # Windows
    _TermiosError = OSError

MAX_LINE = 256  # bytes; a longer "line" is garbage
_IO_ERRORS = (serial.SerialException, OSError, _TermiosError)


class SerialLineDriver(ActuatorDriver):
    """A rig behind a serial port speaking the line protocol in the module docstring."""

    def __init__(self, port: str, baud: int = 115200, timeout: float = 0.2, retries: int = 2,
                 identity: str = "PBN-RIG"):
        super().__init__(port=port, baud=baud, timeout=timeout, retries=retries, identity=identity)
        try:  # ROS parameters may arrive as strings
            self.port, self.baud, self.timeout = str(port), int(baud), float(timeout)
            self.retries, self.identity = int(retries), str(identity)
        except (TypeError, ValueError) as exc:
            raise ConfigError("driver.*", self.params,
                              f"port: str, baud: int, timeout: s, retries: int ({exc})") from None
        if not self.port:
            raise ConfigError("driver.port", port, "a serial device path, e.g. /dev/ttyUSB0")
        if self.baud <= 0 or not self.timeout > 0 or self.retries < 0:
            raise ConfigError("driver.*", self.params, "baud > 0, timeout > 0 s, retries >= 0")
        self.device_version: str | None = None
        self._ser: serial.Serial | None = None

    # --- the ActuatorDriver API: one protocol request each ------------------------------------

    def connect(self) -> None:
        try:
            self._ser = serial.Serial(self.port, self.baud, timeout=self.timeout,
                                      write_timeout=self.timeout, exclusive=True)
        except (*_IO_ERRORS, ValueError) as exc:
            hint = ("another process holds it (a second driver node?)" if "lock" in str(exc).lower()
                    else "check the cable, the path (ls /dev/ttyUSB* /dev/ttyACM* /dev/serial/by-id/) "
                         "and that your user is in the 'dialout' group")
            raise DriverError(f"cannot open serial port {self.port!r}: {exc}; {hint}") from None
        try:
            reply = self._request("ID?", self.identity + " ")
        except DriverError as exc:
            self.close()
            raise DriverError(f"no {self.identity} rig on {self.port!r} (wrong port or baud rate "
                              f"{self.baud}?): {exc}") from None
        self.device_version = reply.strip()

    def enable(self) -> None:
        self._request("EN", "OK")

    def write_targets(self, S: Offsets) -> None:
        s = [float(x) for x in S]
        if len(s) != 4 or not all(math.isfinite(x) for x in s):
            raise DriverError(f"refusing segment targets {S!r}: need 4 finite offsets in mm")
        self._request("T " + " ".join(f"{x:.4f}" for x in s), "OK")

    def set_insertion_speed(self, v: float) -> None:
        v = float(v)
        if not (math.isfinite(v) and v >= 0.0):
            raise DriverError(f"refusing insertion speed {v!r} mm/s: need a finite v >= 0")
        self._request(f"V {v:.4f}", "OK")

    def read_positions(self) -> Offsets:
        return self._request("P?", "P ", parse=_four_floats)

    def stop(self) -> None:
        self._request("STOP", "OK")

    def disable(self) -> None:
        self._request("DIS", "OK")

    def close(self) -> None:
        if self._ser is not None:
            try:
                self._ser.close()
            except _IO_ERRORS:
                pass  # the device is already gone; the port is released either way
            finally:
                self._ser = None

    # --- transport -----------------------------------------------------------------------------

    def _request(self, cmd: str, expect: str, parse=None):
        """Send `cmd`, return the reply after the `expect` prefix (parsed by `parse` if given).

        Silence or a reply that does not match is retried; `ERR` raises at once."""
        if self._ser is None:
            raise DriverError(f"{self.port!r} is not connected: call connect() first (or it was closed)")
        last = None
        for _attempt in range(self.retries + 1):
            try:
                self._ser.reset_input_buffer()
                self._ser.write((cmd + "\n").encode("ascii"))
                raw = self._ser.read_until(b"\n", MAX_LINE)
            except _IO_ERRORS as exc:
                raise DriverError(f"serial port {self.port!r} failed during {cmd!r}: {exc}; "
                                  "was the device unplugged or powered off?") from None
            line = raw.decode("ascii", "replace").strip()
            last = raw or last
            if line == "ERR" or line.startswith("ERR "):
                _, _, rest = line.partition(" ")
                code, _, text = rest.partition(" ")
                raise DriverError(f"device on {self.port!r} refused {cmd!r}: error {code}: {text or line}")
            value = _match(line, expect) if raw.endswith(b"\n") else None
            if value is not None:
                if parse is None:
                    return value
                try:
                    return parse(value)
                except ValueError:
                    pass  # garbled payload: retry
        got = "nothing" if not last else repr(last.decode("ascii", "replace"))
        want = expect + "..." if expect.endswith(" ") else expect
        raise DriverError(f"no valid reply from {self.port!r} to {cmd!r} after {self.retries + 1} "
                          f"attempt(s) of {self.timeout:g} s: expected {want!r}, last received {got}")


def _match(line: str, expect: str) -> str | None:
    """The payload of `line` if it has the expected form: `expect` ending in a space is a prefix
    followed by a payload ("P ", "PBN-RIG "), otherwise the whole line ("OK")."""
    if expect.endswith(" "):
        return line[len(expect):] if line.startswith(expect) and len(line) > len(expect) else None
    return "" if line == expect else None


def _four_floats(text: str) -> Offsets:
    vals = [float(x) for x in text.split()]
    if len(vals) != 4 or not all(math.isfinite(x) for x in vals):
        raise ValueError(text)
    return tuple(vals)  # type: ignore[return-value]
