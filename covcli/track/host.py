"""``covcli track``: upload each robot's trajectory, start them together, watch, stop safely.

:func:`track` runs a whole mission against robot agents (real or simulated) reached by URL:

1. hello: every robot answers with its protocol version, its clock and its state (a robot that
   does not answer, refuses the connection or speaks another version is an error);
2. upload: the trajectory's setpoints as knots (``protocol.setpoint_knots``), in chunks, each
   acknowledged and resent until it is; then the robot's checksum of what it holds must equal ours;
3. start: one instant on the host clock, told to each robot on its own clock (offset measured
   at hello, half the round trip);
4. watch: heartbeats to every robot, status from every robot, every frame and pose logged to
   MCAP; the mission ends when all robots are done, and is stopped for every robot when one
   faults, stops answering (``link_timeout``), passes ``max_error``, or on Ctrl-C.

Every loop is bounded in time. Frames whose tag is not the robot's key (damaged, forged), that
come from another protocol version or another session, repeat or arrive out of order are
dropped, counted and logged, never acted on.
"""

from __future__ import annotations

import math
import select
import time
import uuid
from dataclasses import dataclass, field

from covcli import CovcliError, __version__
from covcli.artefacts import Trajectory, content_hash
from covcli.track import protocol as P
from covcli.track.transport import LinkAddress, open_link, parse_link_url

HEARTBEAT_PERIOD = 0.04  # s: a dozen chances per 0.5 s robot watchdog, so a lossy link does not trip it
RESEND_AFTER = 0.15  # s without an acknowledgement before a frame is sent again
UPLOAD_WINDOW = 16  # chunks in flight per robot


@dataclass
class RobotResult:
    index: int
    url: str
    state: str = "unknown"
    completion: float = 0.0
    rms_error: float = 0.0  # measured by the robot at every control step
    max_error: float = 0.0
    host_rms_error: float = 0.0  # from the poses the robot reported (status rate)
    host_max_error: float = 0.0
    samples: int = 0
    knots: int = 0
    checksum: str = ""
    robot_checksum: str = ""
    reason: str = ""
    dropped: dict = field(default_factory=dict)


@dataclass
class TrackResult:
    robots: list[RobotResult]
    ok: bool
    reason: str
    duration: float
    connected: bool = False  # whether any robot had answered (and so was told to stop on failure)


class RobotLink:
    """One robot: its link, its sequence numbers and what the host knows about it."""

    def __init__(self, index: int, address: LinkAddress, knots: list):
        self.index = index
        self.address = address
        self.knots = knots
        self.chunks = P.chunks_of(knots)
        self.checksum = P.knots_sha256(knots)
        self.link = None
        self.seq = 0
        self.last_seq = None  # of the robot's frames
        self.last_valid = None
        self.offset = 0.0  # robot clock - host clock
        self.speedup = 1.0
        self.hello_sent: dict[int, float] = {}
        self.connected = False
        self.status: dict = {}
        self.state = "unknown"
        self.acked_chunks: set[int] = set()
        self.chunk_sent: dict[int, float] = {}
        self.pending: dict[int, tuple[int, float]] = {}  # seq -> (type, time sent)
        self.acks: dict[int, dict] = {}  # type -> last ack payload
        self.traj_state: dict | None = None
        self.errors = []
        self.poses = 0
        self.err_sq = 0.0
        self.err_max = 0.0
        self.dropped = {"tag": 0, "version": 0, "stale": 0, "malformed": 0, "other_session": 0}
        self.nonce = P.new_nonce()  # ours, for this mission's hello
        self.other_version = None  # the version of the last frame of another protocol version
        self.session = None  # derived from both nonces once the robot answers

    @property
    def traj_id(self) -> int:
        return int(self.checksum[:8], 16)


class Host:
    def __init__(self, traj: Trajectory, robots: dict[int, str], log_path=None, max_error=None,
                 connect_timeout=3.0, link_timeout=1.0, start_delay=0.5, progress=None, upload_timeout=60.0,
                 keys: dict[int, bytes] | None = None):  # fmt: skip
        indexes = sorted(r.index for r in traj.robots)
        if sorted(robots) != indexes:
            raise CovcliError(
                f"the trajectory has robots {_list(indexes)}, but --robot gives {_list(sorted(robots)) or 'none'}: "
                "give one --robot INDEX=URL per robot"
            )
        for name, value in (("connect timeout", connect_timeout), ("link timeout", link_timeout),
                            ("start delay", start_delay)):  # fmt: skip
            if not (math.isfinite(value) and value > 0):
                raise CovcliError(f"{name} must be a positive number of seconds, got {value:g}")
        if max_error is not None and not (math.isfinite(max_error) and max_error > 0):
            raise CovcliError(f"--max-error must be a positive number of metres, got {max_error:g}")
        addresses = {i: parse_link_url(url) for i, url in robots.items()}  # all URLs checked first
        self.traj = traj
        self.max_error = max_error
        self.connect_timeout = connect_timeout
        self.link_timeout = link_timeout
        self.start_delay = start_delay
        self.upload_timeout = upload_timeout
        self.progress = progress
        self.session = uuid.uuid4().hex
        self.t0 = time.monotonic()
        self.keys = {i: (keys or {}).get(i, b"") for i in robots}  # b"": unauthenticated (--insecure)
        self.robots = {}
        for r, k in zip(traj.robots, traj.robot_knots()):
            # version 2 holds knots already; version 1's setpoints are thinned to the knots they need
            knots = P.setpoint_knots(*k.T) if traj.version == 1 else [tuple(map(float, row)) for row in k]
            self.robots[r.index] = RobotLink(r.index, addresses[r.index], knots)
        self.references = {r.index: P.Reference(self.robots[r.index].knots) for r in traj.robots}
        self.log = None
        if log_path is not None:
            from covcli.mcap_io import McapStream

            self.log = McapStream(log_path)
        self.started = False

    # ---------------------------------------------------------------------------------- plumbing

    def now(self) -> float:
        return time.monotonic() - self.t0

    def send(self, robot: RobotLink, msg_type: int, payload) -> int:
        robot.seq += 1
        data = payload if isinstance(payload, bytes) else P.json_payload(payload)
        key = self.keys[robot.index]
        robot.link.send(
            P.encode_frame(msg_type, robot.index, robot.seq, data, robot.session or 0, key, P.HOST)
        )
        if msg_type not in (P.HEARTBEAT,):
            robot.pending[robot.seq] = (msg_type, time.monotonic())
        self._log_frame("sent", robot.index, msg_type, robot.seq, payload)
        return robot.seq

    def poll(self, timeout: float) -> None:
        """Wait up to ``timeout`` for frames from any robot and handle them."""
        links = [r for r in self.robots.values() if r.link is not None]
        if not links:
            time.sleep(timeout)
            return
        try:
            readable, _, _ = select.select([r.link for r in links], [], [], max(0.0, timeout))
        except (OSError, ValueError):
            readable = links
        by_link = {id(r.link): r for r in links}
        for link in readable:
            robot = by_link[id(link)]
            for data in robot.link.receive():
                self.on_frame(robot, data)

    def on_frame(self, robot: RobotLink, data: bytes) -> None:
        try:
            msg_type, _, session, seq, payload = P.decode_frame(data, self.keys[robot.index], P.ROBOT)
        except P.VersionError as exc:
            # such a frame carries no tag this host can check (anyone can send one), so it ends
            # nothing by itself: a robot that never answers in our version is reported with it
            robot.dropped["version"] += 1
            robot.other_version = exc.version
            self._log_frame("dropped", robot.index, None, None, None, f"protocol version {exc.version}")
            return
        except P.FrameError as exc:
            robot.dropped["tag" if "tag" in str(exc) else "malformed"] += 1
            self._log_frame("dropped", robot.index, None, None, None, str(exc))
            return
        try:
            m = P.parse_json_payload(payload)
        except P.FrameError as exc:
            robot.dropped["malformed"] += 1
            self._log_frame("dropped", robot.index, msg_type, seq, None, str(exc))
            return
        if msg_type == P.HELLO_REPLY and not robot.connected and m.get("nonce") == robot.nonce:
            try:
                offered = P.session_id(self.keys[robot.index], robot.nonce, m.get("robot_nonce"))
            except P.FrameError:
                offered = None
            if offered is None or session != offered:
                robot.dropped["malformed"] += 1
                self._log_frame("dropped", robot.index, msg_type, seq, m, "hello reply with a wrong session")
                return
            robot.session = session  # the session starts: both nonces are in it
            robot.last_seq = seq - 1  # the robot's numbering is its own: start our window here
        elif msg_type == P.ERROR and not robot.connected:
            # before hello succeeds the robot's numbering is unknown: take its refusal of our
            # hello as it is (it echoes the hello's nonce; anything else is dropped)
            if m.get("nonce") != robot.nonce:
                robot.dropped["other_session"] += 1
                self._log_frame("dropped", robot.index, msg_type, seq, m, "an error about another hello")
                return
            self._log_frame("received", robot.index, msg_type, seq, m)
            if m.get("code") == "version":
                robot.errors.append(
                    f"robot {robot.index} at {robot.address} refused protocol version {m.get('got')}: it speaks "
                    f"{', '.join(map(str, m.get('speaks', []))) or '?'}"
                )
            else:
                robot.errors.append(
                    f"robot {robot.index} at {robot.address}: {m.get('message', m.get('code'))}"
                )
            return
        if robot.session is None or session != robot.session:
            robot.dropped["other_session"] += 1
            self._log_frame("dropped", robot.index, msg_type, seq, m, "another session")
            return
        if robot.last_seq is None or seq <= robot.last_seq:
            robot.dropped["stale"] += 1
            self._log_frame("dropped", robot.index, msg_type, seq, m, "stale or duplicate")
            return
        robot.last_seq = seq
        robot.last_valid = time.monotonic()
        self._log_frame("received", robot.index, msg_type, seq, m)
        if msg_type == P.HELLO_REPLY:
            self.on_hello_reply(robot, m)
        elif msg_type == P.ACK:
            self.on_ack(robot, m)
        elif msg_type == P.TRAJ_STATE:
            if m.get("traj") == robot.traj_id:
                robot.traj_state = m
        elif msg_type == P.STATUS:
            self.on_status(robot, m)
        elif msg_type == P.ERROR:
            robot.errors.append(f"robot {robot.index} at {robot.address}: {m.get('message', m.get('code'))}")

    def on_hello_reply(self, robot: RobotLink, m: dict) -> None:
        sent = robot.hello_sent.get(m.get("ack"))
        if m.get("nonce") != robot.nonce or sent is None:
            return
        received = time.monotonic()
        try:
            robot.offset = float(m["clock"]) - (sent + received) / 2.0
            robot.speedup = float(m.get("speedup", 1.0))
        except (KeyError, TypeError, ValueError):
            return
        if not (math.isfinite(robot.speedup) and robot.speedup > 0):
            robot.speedup = 1.0
        robot.state = str(m.get("state", "unknown"))
        robot.connected = True

    def on_ack(self, robot: RobotLink, m: dict) -> None:
        seq = m.get("ack")
        entry = robot.pending.pop(seq, None) if isinstance(seq, int) else None
        if m.get("type") == P.TRAJ_CHUNK and m.get("ok") and m.get("traj") == robot.traj_id:
            index = m.get("chunk")
            if isinstance(index, int):
                robot.acked_chunks.add(index)
            return
        if entry is not None:
            robot.acks[entry[0]] = m

    def on_status(self, robot: RobotLink, m: dict) -> None:
        robot.status = m
        robot.state = str(m.get("state", robot.state))
        if robot.state in ("running", "done") and self.started:
            try:
                t, x, y, h = float(m["t"]), float(m["x"]), float(m["y"]), float(m["heading"])
            except (KeyError, TypeError, ValueError):
                return
            ref = self.references[robot.index].at(t)
            err = math.hypot(ref[0] - x, ref[1] - y)
            robot.poses += 1
            robot.err_sq += err * err
            robot.err_max = max(robot.err_max, err)
            if self.log is not None:
                from covcli.mcap_io import pose_message, transform_message

                now = self.now()
                self.log.write(self.ch_pose[robot.index], now, pose_message(now, x, y, h))
                self.log.write(self.ch_tf, now, transform_message(now, f"robot_{robot.index}", x, y, h))
                self.log.write(
                    self.ch_ref[robot.index], now, pose_message(now, ref[0], ref[1], math.degrees(ref[2]))
                )
                self.log.write(
                    self.ch_status[robot.index], now, {**m, "robot": robot.index, "host_error": err}
                )

    # -------------------------------------------------------------------------------- the phases

    def fail(self, message: str) -> None:
        raise CovcliError(message)

    def first_error(self) -> None:
        for robot in self.robots.values():
            if robot.errors:
                self.fail(robot.errors[0])

    def connect(self) -> None:
        for robot in self.robots.values():
            robot.link = open_link(robot.address)
        deadline = time.monotonic() + self.connect_timeout
        last_sent = {}
        while True:
            self.first_error()
            waiting = [r for r in self.robots.values() if not r.connected]
            if not waiting:
                return
            now = time.monotonic()
            if now > deadline:
                r = waiting[0]
                if r.other_version is not None:
                    self.fail(f"robot {r.index} at {r.address} speaks protocol version {r.other_version}; "
                              f"this covcli speaks version {P.PROTOCOL_VERSION}")  # fmt: skip
                why = (
                    "the connection is refused (nothing listens there)"
                    if r.link.refused
                    else (f"no reply to hello in {self.connect_timeout:g} s")
                )
                self.fail(f"robot {r.index} at {r.address} does not answer: {why}")
            for r in waiting:
                if now - last_sent.get(r.index, -1.0) >= 0.2:
                    seq = self.send(
                        r, P.HELLO, {"nonce": r.nonce, "robot": r.index, "host": f"covcli {__version__}"}
                    )
                    r.hello_sent[seq] = time.monotonic()
                    last_sent[r.index] = now
            self.poll(0.02)

    def upload(self) -> None:
        deadline = time.monotonic() + self.upload_timeout
        begin = {}
        end_sent = {}
        for r in self.robots.values():
            begin[r.index] = None
        while True:
            self.first_error()
            now = time.monotonic()
            if now > deadline:
                slow = [r for r in self.robots.values() if not self._verified(r)]
                self.fail(f"robot {slow[0].index} at {slow[0].address}: the trajectory upload did not complete in "
                          f"{self.upload_timeout:g} s ({len(slow[0].acked_chunks)} of {len(slow[0].chunks)} chunks acknowledged)")  # fmt: skip
            done = True
            for r in self.robots.values():
                if self._verified(r):
                    continue
                done = False
                ack = r.acks.get(P.TRAJ_BEGIN)
                if ack is None:
                    if begin[r.index] is None or now - begin[r.index] > RESEND_AFTER:
                        self.send(r, P.TRAJ_BEGIN, {"traj": r.traj_id, "knots": len(r.knots), "chunks": len(r.chunks),
                                                    "sha256": r.checksum})  # fmt: skip
                        begin[r.index] = now
                    continue
                if not ack.get("ok"):
                    self.fail(f"robot {r.index} at {r.address} refused the trajectory: {ack.get('info', '')}")
                missing = [i for i in range(len(r.chunks)) if i not in r.acked_chunks]
                in_flight = 0
                for i in missing:
                    sent = r.chunk_sent.get(i)
                    if sent is not None and now - sent <= RESEND_AFTER:
                        in_flight += 1
                        continue
                    if in_flight >= UPLOAD_WINDOW:
                        break
                    self.send(r, P.TRAJ_CHUNK, P.pack_chunk(r.traj_id, i, r.chunks[i]))
                    r.chunk_sent[i] = now
                    in_flight += 1
                if not missing:
                    state = r.traj_state
                    if state is not None and not state.get("complete"):
                        # the robot lacks chunks we think it has (their acks were forged? no:
                        # lost state on its side): forget them and send again
                        for i in state.get("missing", []):
                            r.acked_chunks.discard(i)
                            r.chunk_sent.pop(i, None)
                        if state.get("sha256") and state["sha256"] != r.checksum and not state.get("missing"):
                            self.fail(f"robot {r.index} at {r.address}: trajectory checksum mismatch "
                                      f"({state['sha256'][:12]} on the robot, {r.checksum[:12]} sent)")  # fmt: skip
                        r.traj_state = None
                    if now - end_sent.get(r.index, -1.0) > RESEND_AFTER:
                        self.send(r, P.TRAJ_END, {"traj": r.traj_id})
                        end_sent[r.index] = now
            if done:
                return
            self.poll(0.005)

    def _verified(self, r: RobotLink) -> bool:
        s = r.traj_state
        return bool(s and s.get("complete") and s.get("sha256") == r.checksum)

    def start(self) -> float:
        start_host = time.monotonic() + self.start_delay
        deadline = time.monotonic() + self.start_delay + self.connect_timeout
        sent = {}
        for r in self.robots.values():
            r.acks.pop(P.START, None)
        while True:
            self.first_error()
            now = time.monotonic()
            waiting = [r for r in self.robots.values() if P.START not in r.acks]
            if not waiting:
                break
            if now > deadline:
                self.fail(f"robot {waiting[0].index} at {waiting[0].address} did not acknowledge the start")
            for r in waiting:
                if now - sent.get(r.index, -1.0) > RESEND_AFTER:
                    self.send(r, P.START, {"traj": r.traj_id, "start_at": start_host + r.offset})
                    sent[r.index] = now
            self.poll(0.005)
        for r in self.robots.values():
            ack = r.acks[P.START]
            if not ack.get("ok"):
                self.fail(f"robot {r.index} at {r.address} refused to start: {ack.get('info', '')}")
            # what the robot said before the start (its hello: "done" after an earlier mission)
            # must not end this one
            r.state, r.status = "waiting", {}
        self.started = True
        return start_host

    def watch(self, start_host: float) -> str:
        """Heartbeats and status until every robot is done; returns why it ended."""
        longest = max(self.references[i].duration / r.speedup for i, r in self.robots.items())
        deadline = start_host + longest + 15.0 + self.link_timeout
        next_beat = time.monotonic()
        for r in self.robots.values():
            r.last_valid = time.monotonic()
        while True:
            now = time.monotonic()
            if now >= next_beat:
                for r in self.robots.values():
                    self.send(r, P.HEARTBEAT, {"state": "running"})
                next_beat = now + HEARTBEAT_PERIOD
            self.poll(min(0.02, max(0.0, next_beat - now)))
            self.first_error()
            now = time.monotonic()
            if self.progress is not None:
                self.progress(self)
            for r in self.robots.values():
                if now - r.last_valid > self.link_timeout:
                    self.fail(f"robot {r.index} at {r.address} stopped answering (nothing valid for "
                              f"{self.link_timeout:g} s)")  # fmt: skip
                if r.state in ("fault", "stopped", "estopped"):
                    self.fail(f"robot {r.index} stopped: {r.status.get('reason') or r.state}")
                if self.max_error is not None and r.status.get("state") == "running":
                    err = float(r.status.get("error", 0.0))
                    if err > self.max_error:
                        self.fail(f"robot {r.index} is {100 * err:.1f} cm off its trajectory, more than "
                                  f"--max-error {100 * self.max_error:.1f} cm")  # fmt: skip
            if all(r.state == "done" for r in self.robots.values()):
                return "every robot completed its trajectory"
            if now > deadline:
                self.fail(f"the mission did not end in {deadline - start_host:.0f} s")

    def stop_all(self, kind=P.STOP, timeout=1.0) -> None:
        """Tell every connected robot to stop, resending until it acknowledges (bounded)."""
        robots = [r for r in self.robots.values() if r.link is not None]
        for r in robots:
            r.acks.pop(kind, None)
        deadline = time.monotonic() + timeout
        sent = {}
        while time.monotonic() < deadline:
            waiting = [r for r in robots if kind not in r.acks]
            if not waiting:
                return
            now = time.monotonic()
            for r in waiting:
                if now - sent.get(r.index, -1.0) > 0.05:
                    self.send(r, kind, {})
                    sent[r.index] = now
            self.poll(0.01)

    # ----------------------------------------------------------------------------------- logging

    def _open_log(self) -> None:
        if self.log is None:
            return
        from covcli.mcap_io import lines_message

        self.ch_frames = self.log.channel("/track/frames", "covcli.TrackFrame", FRAME_SCHEMA)
        self.ch_tf = self.log.channel("/tf", "foxglove.FrameTransform")
        self.ch_pose, self.ch_ref, self.ch_status = {}, {}, {}
        for i in sorted(self.robots):
            self.ch_pose[i] = self.log.channel(f"/robot_{i}/pose", "foxglove.PoseInFrame", robot=i)
            self.ch_ref[i] = self.log.channel(f"/robot_{i}/reference", "foxglove.PoseInFrame", robot=i)
            self.ch_status[i] = self.log.channel(
                f"/robot_{i}/status", "covcli.TrackStatus", STATUS_SCHEMA, robot=i
            )
        ch_paths = self.log.channel("/paths", "foxglove.SceneUpdate")
        planned = {i: ([(k[1], k[2]) for k in r.knots], {"kind": "planned"}) for i, r in self.robots.items()}
        self.log.write(ch_paths, 0.0, lines_message(planned, thickness=0.01))
        self.log.metadata("covcli", {"version": __version__, "trajectory": content_hash(self.traj),
                                     "session": self.session})  # fmt: skip

    def _log_frame(self, direction, robot, msg_type, seq, payload, reason="") -> None:
        if self.log is None or not hasattr(self, "ch_frames"):
            return
        if isinstance(payload, bytes):
            try:
                traj_id, index, knots = P.unpack_chunk(payload)
                shown = {"traj": traj_id, "chunk": index, "knots": len(knots)}
            except P.FrameError:
                shown = {"bytes": len(payload)}
        else:
            shown = payload
        self.log.write(self.ch_frames, self.now(), {
            "direction": direction, "robot": robot, "type": P.MESSAGE_NAMES.get(msg_type, "unknown"),
            "seq": seq if seq is not None else -1, "payload": shown if shown is not None else {}, "reason": reason,
        })  # fmt: skip

    # -------------------------------------------------------------------------------------- run

    def run(self) -> TrackResult:
        ok, reason = False, ""
        interrupted = False
        try:
            self._open_log()
            self.connect()
            self.upload()
            start_host = self.start()
            reason = self.watch(start_host)
            ok = True
        except KeyboardInterrupt:
            interrupted = True
            reason = "interrupted"
        except CovcliError as exc:
            reason = str(exc)
        finally:
            if not ok:
                self.stop_all(P.STOP)
            if self.log is not None:
                self.log.close()
            for r in self.robots.values():
                if r.link is not None:
                    r.link.close()
        result = TrackResult(robots=[self._result(r) for r in self.robots.values()], ok=ok, reason=reason,
                             duration=self.now(), connected=any(r.connected for r in self.robots.values()))  # fmt: skip
        if interrupted:
            raise KeyboardInterrupt
        return result

    def _result(self, r: RobotLink) -> RobotResult:
        s = r.status
        state = r.traj_state or {}
        return RobotResult(
            index=r.index, url=str(r.address), state=r.state,
            completion=float(s.get("progress", 0.0)) if r.state != "done" else 1.0,
            rms_error=float(s.get("rms", 0.0)), max_error=float(s.get("max", 0.0)),
            host_rms_error=math.sqrt(r.err_sq / r.poses) if r.poses else 0.0, host_max_error=r.err_max, samples=r.poses,
            knots=len(r.knots), checksum=r.checksum, robot_checksum=str(state.get("sha256", "")),
            reason=str(s.get("reason", "")), dropped={"host": dict(r.dropped), "robot": s.get("dropped", {})},
        )  # fmt: skip


FRAME_SCHEMA = {
    "title": "covcli.TrackFrame",
    "type": "object",
    "properties": {
        "direction": {"type": "string", "enum": ["sent", "received", "dropped"]},
        "robot": {"type": "integer"},
        "type": {"type": "string"},
        "seq": {"type": "integer"},
        "payload": {"type": "object"},
        "reason": {"type": "string"},
    },
    "required": ["direction", "robot", "type", "seq", "payload", "reason"],
}
STATUS_SCHEMA = {
    "title": "covcli.TrackStatus",
    "type": "object",
    "properties": {
        "robot": {"type": "integer"},
        "state": {"type": "string"},
        "t": {"type": "number"},
        "x": {"type": "number"},
        "y": {"type": "number"},
        "heading": {"type": "number"},
        "progress": {"type": "number"},
        "error": {"type": "number"},
        "host_error": {"type": "number"},
    },
    "required": ["robot", "state", "t", "x", "y", "heading", "progress", "error"],
}


def _list(values) -> str:
    return ", ".join(map(str, values))


def track(traj: Trajectory, robots: dict[int, str], log_path=None, max_error=None, connect_timeout=3.0,
          link_timeout=1.0, start_delay=0.5, progress=None, keys: dict[int, bytes] | None = None) -> TrackResult:  # fmt: skip
    """Run one mission (see the module docstring). ``robots`` maps robot index -> URL, ``keys``
    robot index -> the key it shares with the host (missing or b"": frames carry a tag anyone
    can make, as with ``--insecure``).

    Errors before any robot moved raise CovcliError; once robots run, the result says whether
    the mission completed (``ok``) and why it ended, and every robot has been told to stop.
    """
    host = Host(traj, robots, log_path=log_path, max_error=max_error, connect_timeout=connect_timeout,
                link_timeout=link_timeout, start_delay=start_delay, progress=progress, keys=keys)  # fmt: skip
    return host.run()
