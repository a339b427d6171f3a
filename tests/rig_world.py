"""The rig without the rig, for the two-PC rehearsal: the serial device, the needle in tissue and
the EM tracker, as one process on the "rig PC".

    python tests/rig_world.py --config config/case1_aurora.yaml --igtl-port 18944 --log world.jsonl

- The actuator is `pbn_drivers.fake_rig.FakeRigDevice` on a pty, unchanged: the serial protocol
  the example driver (`SerialLineDriver`) is tested against, servos that move toward their
  targets at `--servo-rate` mm/s, an insertion speed set by `V`, held by `STOP`.
- The needle is the sim's plant (`pbn_sim.plant.NeedlePlant`, eq. 1 with the config's EFM and
  disturbance), integrated every `--tick` s of wall time from the offsets and the insertion speed
  the device has *really* reached (read from the device's own state, not from the commands), so a
  stale stop or a halt shows up in the tip exactly as the actuator did it. The disturbance's time
  is the time since the insertion first moved (the sim's t = 0 at /pbn/start).
- The tracker is the sim's `TrackerModel` (the config's rate, white noise, latency, 5-DOF roll
  rebuild, seed) sampling the true tip at `sim.tracker_rate`, served as OpenIGTLink TRANSFORMs
  (mm, device `--device`) by a pyigtl server on 127.0.0.1: what PLUS Server would stream.
  `pbn_tracking.igtl_node` reads it like a real tracker.

Why a test-side process and not fake_rig.py: the plant and the tracker model live in pbn_sim,
the initial state in pbn (the application), and pbn_drivers may import neither (tests/test_layers.py);
the device stays the protocol fixture, and this file composes the three.

First stdout line: {"port": "/dev/pts/N", "igtl_port": P}. The log (JSON lines, one per tick):
mono (time.monotonic), wall (time.time), ts (the TRANSFORM timestamp, --stamp), t (insertion time), v (mm/s, 0 unless enabled), S (the
device's offsets, mm), x (the tip state: mm, rad), plus one {"sent": ...} line per tracker sample.
Runs until SIGINT/SIGTERM or --duration.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import signal
import sys
import time
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("--igtl-port", type=int, default=18944)
    ap.add_argument("--device", default="NeedleToTracker")
    ap.add_argument("--servo-rate", type=float, default=4.0, help="segment servo speed [mm/s]")
    ap.add_argument("--tick", type=float, default=0.005, help="plant update period [s] (RK4 at sim.dt inside)")
    ap.add_argument("--duration", type=float, default=600.0, help="stop after this long [s]")
    ap.add_argument("--stamp", choices=("wall", "world"), default="wall",
                    help="TRANSFORM timestamps: time.time() (as PLUS stamps), or s since this process started")
    ap.add_argument("--log", required=True)
    a = ap.parse_args(argv)

    import pyigtl

    from pbn.config import build_path, load_config
    from pbn.loop import initial_state
    from pbn_drivers.fake_rig import FakeRigDevice
    from pbn_interfaces_py.needle import project
    from pbn_interfaces_py.rotations import rotation
    from pbn_sim.plant import NeedlePlant
    from pbn_sim.tracker import TrackerModel

    cfg = load_config(Path(a.config))
    x = initial_state(cfg, build_path(cfg))
    sc, nd = cfg.sim, cfg.needle
    dev = FakeRigDevice(rate=a.servo_rate, travel=cfg.allocator.b_upper + 5.0, initial=sc.initial_offsets)
    stop = []
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    srv = pyigtl.OpenIGTLinkServer(port=a.igtl_port, local_server=True)
    for s in old:  # pyigtl's server installs its own handlers: ours end the loop below
        signal.signal(s, lambda *_: stop.append(1))
    print(json.dumps({"port": dev.port, "igtl_port": a.igtl_port}), flush=True)

    tracker = TrackerModel(sc)
    plants: dict[float, NeedlePlant] = {}
    log = open(a.log, "w", buffering=1)
    t_ins = None  # insertion time origin: the first tick with the insertion moving
    t_plant = 0.0
    mono0 = last = time.monotonic()
    next_sample = last
    period = sc.control_period
    try:
        while not stop and last - mono0 < a.duration:
            time.sleep(max(0.0, min(a.tick, next_sample - time.monotonic())))
            now = time.monotonic()
            with dev._lock:  # the device's state right now (positions advanced to now)
                dev._advance()
                S = tuple(dev._pos)
                v = dev.insertion_speed if dev.enabled else 0.0
            dt = now - last
            last = now
            if v > 0 and t_ins is None:
                t_ins = now
            if v > 0 and dt > 0:
                plant = plants.get(v) or plants.setdefault(v, NeedlePlant(dataclasses.replace(nd, v1=v),
                                                                          cfg.disturbance))
                dy, dz = project(S, nd.offset_ref)
                n = max(1, math.ceil(dt / sc.dt - 1e-9))
                h = dt / n
                for i in range(n):
                    x = plant.step(t_plant + i * h, x, dy, dz, h)
                t_plant += dt
            wall = time.time()
            ts = wall if a.stamp == "wall" else now - mono0
            log.write(json.dumps({"mono": now, "wall": wall, "ts": ts, "t": t_plant, "v": v, "S": S, "x": x}) + "\n")
            if now >= next_sample:  # a tracker sample of the true tip, served over OpenIGTLink
                next_sample += period
                if next_sample < now:
                    next_sample = now + period
                m = tracker.measure(x[:3], rotation(*x[3:6]))
                if m is not None and srv.is_connected():
                    T = np.eye(4)
                    T[:3, :3] = np.reshape(m[1], (3, 3))
                    T[:3, 3] = m[0]
                    srv.send_message(pyigtl.TransformMessage(T, timestamp=ts, device_name=a.device),
                                     wait=False)
                    log.write(json.dumps({"sent": now, "p": list(m[0])}) + "\n")
    finally:
        log.close()
        srv.stop()
        dev.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
