"""safety node: the supervisor of the insertion. It halts on tracker loss and relays resume requests.

Sub /pbn/tip_pose (only poses the pose gate accepts count: a stream of bad samples is a tracker
loss too), /pbn/start, /pbn/resume, /pbn/halt (a halt another node announces is adopted). Pub
/pbn/halt (std_msgs/Bool, transient-local: false at start, true on a halt and again every 0.5 s
while halted, false after a resume), /pbn/authority (the signed resume token that alone clears the
other nodes' sticky halts, pbn_interfaces_py.halt), /diagnostics (ERROR while halted, with the
reason). Without a key ($PBN_HALT_KEY) no resume can be signed: every halt is final.

Serves (std_srvs/Trigger, names relative to the node's namespace; answers signed, pbn_safety.answers):
/pbn/safety/halt (anyone may halt: a halt like an announced one, resumable), /pbn/safety/status
(the state as JSON) and /pbn/safety/resume (the verdict on the latest signed request that came on
/pbn/resume, pbn_safety.verdicts: a call itself never resumes).

The timeouts run on the wall clock (a 10 ms timer), so this supervises a rig or a `--clock wall`
run; in lockstep (`clock_mode: sim`) time passes only with messages, so the tracker-loss check is
off there and only external halts and resumes apply.
"""

from __future__ import annotations

import os
import time

import rclpy.node

from pbn_interfaces_py import topics as tp
from pbn_interfaces_py.authority import KEY_ENV, REQUEST, RESUME, Signer, Verifier, load_key
from pbn_interfaces_py.halt import SUPERVISOR
from pbn_interfaces_py.step_params import StepParams
from pbn_ros import msgs
from pbn_ros.node import publisher, run_node, subscription
from pbn_ros.ros_params import declare_config
from pbn_ros.services import create_service

from . import answers
from .config import SafetyConfig
from .gate import PoseGate
from .supervisor import SafetySupervisor
from .verdicts import GRANTED, ResumeVerdicts

HALT_REASON = "halt requested through the halt service (pbn halt, or a call of /pbn/safety/halt)"


class SafetyNode(rclpy.node.Node):
    def __init__(self, **kwargs):
        super().__init__("safety", **kwargs)
        self.cfg = declare_config(self, "safety", SafetyConfig)
        step = declare_config(self, "step", StepParams)
        self.mode, self.duration = step.clock_mode, step.duration
        self.sup = SafetySupervisor(self.cfg)
        self.gate = PoseGate(self.cfg)
        self.Bool = msgs.msg_class(tp.HALT)
        self.pub_halt = publisher(self, tp.HALT)
        self.pub_diag = publisher(self, tp.DIAGNOSTICS)
        self.pub_auth = publisher(self, tp.AUTHORITY)
        key = load_key()
        self.signer = Signer(key, SUPERVISOR) if key is not None else None
        self.requests = Verifier(key)  # users' resume requests (pbn resume signs them)
        self.own_true_at = self.resumed_at = -1.0
        self.verdicts = ResumeVerdicts()
        self.since = time.time()  # the last change of state (wall clock), for the status service
        self.pub_halt.publish(self.Bool(data=False))
        subscription(self, tp.TIP_POSE, self.on_pose)
        subscription(self, tp.START, self.on_start)
        subscription(self, tp.RESUME, self.on_resume)
        subscription(self, tp.HALT, self.on_halt)
        create_service(self, tp.HALT_SRV, self.on_halt_srv)
        create_service(self, tp.STATUS_SRV, self.on_status_srv)
        create_service(self, tp.RESUME_SRV, self.on_resume_srv)
        self.create_timer(1.0, self.publish_diagnostics)
        self.create_timer(0.5, self.reassert)
        if self.mode == "wall":
            self.create_timer(0.01, lambda: self.apply(self.sup.tick(time.monotonic())))

    def on_start(self, _msg) -> None:
        if self.sup.started_at is None:
            self.sup.start(time.monotonic(), self.duration)

    def on_pose(self, msg) -> None:
        if self.gate.check(*msgs.read_pose_quaternion(msg)) is None:
            self.apply(self.sup.pose(time.monotonic()))

    def on_halt(self, msg) -> None:
        """A `true` on /pbn/halt: another node halted (the actuator's deadline, pbn run, a user).
        Our own re-assertion may arrive after a resume that followed it within 0.1 s: not adopted."""
        now = time.monotonic()
        if msg.data and not (self.resumed_at > self.own_true_at and now - self.own_true_at < 0.1):
            self.apply(self.sup.announced())

    def reassert(self) -> None:
        """While halted, say so again (a node that missed it, or joined late, halts too)."""
        if self.sup.state == "halted":
            self.own_true_at = time.monotonic()
            self.pub_halt.publish(self.Bool(data=True))

    def on_resume(self, msg) -> None:
        if self.signer is None and self.sup.state == "halted":
            self.get_logger().warning(f"resume request: refused, no {KEY_ENV}: this supervisor cannot sign a "
                                      "resume (pbn run sets it; README 'Across machines')")
            return
        tok = self.requests.verify(msg.data, time.time_ns())
        if tok is None or tok.kind != REQUEST:
            self.verdicts.refused_unsigned += 1
            self.get_logger().warning("resume request: refused, not signed with this run's key (or replayed): "
                                      "`pbn resume` on the machine of pbn run reads it, elsewhere pass --key-file")
            return
        v, d = self.verdicts.judge(tok.sender, tok.seq, self.sup, time.monotonic(), time.time())
        if v.outcome != GRANTED:
            self.get_logger().warning(f"resume request {v.request}: {v.reason}")
        self.apply(d, f" (request {v.request})")

    # ------------------------------------------------------------------ services (std_srvs/Trigger)
    def _answer(self, resp, success: bool, body: dict):
        resp.success, resp.message = success, answers.seal(body, self.signer, time.time_ns())
        return resp

    def on_halt_srv(self, _req, resp):
        """Anyone may stop the rig: halted at once (resumable by a signed request)."""
        d = self.sup.requested(HALT_REASON)
        self.apply(d)
        return self._answer(resp, *answers.halt_answer(self.sup, d))

    def on_status_srv(self, _req, resp):
        return self._answer(resp, *answers.status_answer(self.sup, self.verdicts, self.since))

    def on_resume_srv(self, _req, resp):
        """The verdict on the latest signed request; never resumes by itself (the call is unsigned)."""
        ns = self.get_namespace()
        fix = (f"pbn resume --domain {os.environ.get('ROS_DOMAIN_ID', '0')}"
               + (f" --namespace {ns}" if ns not in ("", "/") else ""))
        return self._answer(resp, *answers.resume_answer(self.sup, self.verdicts, fix, self.signer is not None))

    def apply(self, d, note: str = "") -> None:
        if d.changed and not d.halted:
            self.gate.reset()  # the jump reference starts again from the first pose after a halt
            self.resumed_at = time.monotonic()
            if self.signer is None:  # (cannot happen through on_resume; resume: auto without a key)
                self.apply(self.sup.halt("no key to sign a resume: the halt stays (final)"))
                return
            self.pub_auth.publish(msgs.msg_class(tp.AUTHORITY)(data=self.signer.sign(RESUME, time.time_ns())))
        if d.changed:
            self.since = time.time()
            if d.halted:
                self.own_true_at = time.monotonic()
            self.pub_halt.publish(self.Bool(data=d.halted))
            if d.halted:  # (rclpy: one severity per logging call site)
                self.get_logger().error("HALT: " + d.reason + note)
            else:
                self.get_logger().info("RESUME: " + d.reason + note)
            self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        lg = self.sup.log()
        msgs.publish_diagnostics(self.pub_diag, self, "safety", 2 if lg["state"] == "halted" else 0,
                               lg["reason"] or lg["state"],
                               {k: v for k, v in lg.items() if k != "reason"} | self.verdicts.counters())


# the node class `pbn_ros.container` (graph.compose) instantiates
NODE = SafetyNode


def main(args=None) -> None:
    run_node(SafetyNode, args)


if __name__ == "__main__":
    main()
