"""covcli track: the codec, the knots, whole missions against simulated robots, faults, bad input.

Every socket is on 127.0.0.1; every loop and thread here is bounded in count and time.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import random
import select
import shutil
import socket
import struct
import subprocess
import sys
import threading
import time
import tty
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcli.artefacts import save_artefact
from covcli.divide import divide
from covcli.maps import load_map
from covcli.mcap_io import read_summary
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.track import protocol as P
from covcli.track import robot_agent as A
from covcli.track.host import Host
from covcli.track.sim import sim_agent
from covcli.trajectory import trajectory

from .conftest import ARENA, ROOT

AGENT_FILE = ROOT / "covcli" / "track" / "robot_agent.py"
SPEEDUP = 10.0

# ------------------------------------------------------------------------------------------ codec


def ref_cobs_decode(data: bytes) -> bytes:
    """COBS written the plain way: each code byte says where the next zero is."""
    out, i = b"", 0
    while i < len(data):
        code = data[i]
        out += data[i + 1 : i + code]
        i += code
        if code < 255 and i < len(data):
            out += b"\x00"
    return out


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=1200) | st.lists(st.sampled_from([0, 1, 255]), max_size=600).map(bytes))
def test_cobs_round_trip_has_no_zero_bytes(data):
    encoded = P.cobs_encode(data)
    assert 0 not in encoded
    assert len(encoded) <= len(data) + 1 + len(data) // 254 + 1
    assert P.cobs_decode(encoded) == data == ref_cobs_decode(encoded)


@settings(max_examples=300, deadline=None)
@given(st.integers(1, 13), st.integers(0, 65535), st.integers(0, 2**32 - 1), st.binary(max_size=P.MAX_PAYLOAD),
       st.integers(0, 2**31), st.integers(0, 2**64 - 1), st.sampled_from([b"", b"k" * 16, b"another key 1234"]))  # fmt: skip
def test_frames_round_trip_and_any_damage_is_caught(msg_type, robot, seq, payload, seed, session, key):
    frame = P.encode_frame(msg_type, robot, seq, payload, session, key, P.HOST)
    assert P.decode_frame(frame, key, P.HOST) == (msg_type, robot, session, seq, payload)
    for other_key, sender in ((key + b"x", P.HOST), (key, P.ROBOT)):  # another key; reflected back
        with pytest.raises(P.FrameError, match="tag"):
            P.decode_frame(frame, other_key, sender)
    rng = random.Random(seed)
    damaged = bytearray(frame)
    how = rng.randrange(3)
    if how == 0:  # flip 1..3 bits anywhere
        for _ in range(rng.randint(1, 3)):
            damaged[rng.randrange(len(damaged))] ^= 1 << rng.randrange(8)
    elif how == 1:  # truncate
        damaged = damaged[: rng.randrange(len(damaged))]
    else:  # append junk
        damaged += bytes([rng.randrange(256)])
    if bytes(damaged) != frame:
        with pytest.raises(P.FrameError):
            P.decode_frame(bytes(damaged), key, P.HOST)


def _v1_frame(msg_type, robot, seq, payload):
    """A frame of protocol version 1 (header, payload, CRC32), as a robot of that version sends."""
    body = struct.pack("<BBHIH", 1, msg_type, robot, seq, len(payload)) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def test_a_frame_of_another_version_is_recognised_as_such():
    frame = P.encode_frame(P.HELLO, 0, 1, b"{}", version=3)
    with pytest.raises(P.VersionError) as info:
        P.decode_frame(frame)
    assert info.value.version == 3
    old = _v1_frame(P.HELLO, 0, 1, b"{}")
    with pytest.raises(P.VersionError) as info:
        P.decode_frame(old)
    assert info.value.version == 1
    # a damaged frame of version 1 is not taken for a version mismatch
    with pytest.raises(P.FrameError) as info:
        P.decode_frame(old[:-1] + bytes([old[-1] ^ 1]))
    assert not isinstance(info.value, P.VersionError)


def test_stream_deframer_splits_resynchronises_and_drops_garbage():
    frames = [P.encode_frame(P.STATUS, 1, i, b'{"a":%d}' % i) for i in range(5)]
    stream = b"\x00garbage-without-delimiter" + b"".join(b"\x00" + P.cobs_encode(f) + b"\x00" for f in frames)
    deframer = P.StreamDeframer()
    got = []
    for i in range(0, len(stream), 7):  # arbitrary read sizes
        got += deframer.feed(stream[i : i + 7])
    decoded = []
    for g in got:
        with contextlib.suppress(P.FrameError):
            decoded.append(P.decode_frame(g))
    assert [d[3] for d in decoded] == [0, 1, 2, 3, 4]


# ------------------------------------------------------------------------------------------ knots


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-180, 180)), min_size=1, max_size=12),
       st.floats(0.005, 0.05))  # fmt: skip
def test_knots_reproduce_every_setpoint(segments, dt):
    # a robot driving piecewise-linear motions: each segment a displacement and a turn
    t = np.arange(0, len(segments) * 1.0 + 1e-9, dt)
    knot_t = np.arange(len(segments) + 1) * 1.0
    kx = np.concatenate([[0], np.cumsum([s[0] for s in segments])])
    ky = np.concatenate([[0], np.cumsum([s[1] for s in segments])])
    kh = np.concatenate([[0], np.cumsum([s[2] for s in segments])])
    x, y, h = np.interp(t, knot_t, kx), np.interp(t, knot_t, ky), np.interp(t, knot_t, kh)
    wrapped = (h + 180) % 360 - 180
    knots = P.setpoint_knots(t, x, y, wrapped)
    assert len(knots) <= len(segments) + 1 + 2 * len(segments)  # about one knot per corner
    ref = P.Reference(knots)
    for i in range(len(t)):
        rx, ry, rh, _, _ = ref.at(t[i])
        assert math.hypot(rx - x[i], ry - y[i]) <= P.POSITION_TOLERANCE * 1.01 + 1e-12
        assert abs((math.degrees(rh) - wrapped[i] + 180) % 360 - 180) <= P.HEADING_TOLERANCE * 1.01 + 1e-9


def test_reference_feed_forward_matches_the_motion():
    ref = P.Reference([(0, 0, 0, 0), (10, 1, 0, 0), (11, 1, 0, 90), (21, 1, 1, 90)])
    assert ref.at(5)[:2] == (0.5, 0.0) and math.isclose(ref.at(5)[3], 0.1)
    x, y, h, v, w = ref.at(10.5)
    assert (x, y, v) == (1, 0, 0) and math.isclose(math.degrees(h), 45) and math.isclose(w, math.pi / 2)
    assert math.isclose(ref.at(15)[3], 0.1) and ref.at(30)[:2] == (1, 1)


# ---------------------------------------------------------------------------------------- missions


def make_trajectory(starts, cell_size=0.4):
    mm = movement_map(load_map(ARENA), cell_size=cell_size)
    # the report's planner: these tests are about the link and the controller, and their error
    # bounds were measured on its paths
    return trajectory(plan(divide(mm, starts), planner="greedy"), max_turn_rate=90.0)


@pytest.fixture(scope="module")
def arena_four():
    good = load_map(ARENA).start_sets["good"]
    return make_trajectory(list(good) + [(-2.5, 1.0, 180.0)])


@pytest.fixture(scope="module")
def arena_one():
    return make_trajectory([(2.6, -1.2, 180.0)], cell_size=0.6)


class AgentThread:
    """A simulated robot agent in a thread of this process, stopped at exit (bounded)."""

    def __init__(self, link, limit=120.0, **kwargs):
        kwargs.setdefault("speedup", SPEEDUP)
        self.agent, self.sim = sim_agent(link, **kwargs)
        self.link = link
        self.acted = []  # (type, seq, payload) of every frame the agent acted on
        handle_message, handle_chunk = self.agent.on_message, self.agent.on_chunk
        self.agent.on_message = lambda t, s, m: (
            self.acted.append((t, s, P.json_payload(m))),
            handle_message(t, s, m),
        )
        self.agent.on_chunk = lambda s, payload: (
            self.acted.append((P.TRAJ_CHUNK, s, payload)),
            handle_chunk(s, payload),
        )
        self.thread = threading.Thread(
            target=self.agent.run, kwargs={"deadline": time.monotonic() + limit}, daemon=True
        )

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.agent.running = False
        self.thread.join(5.0)
        self.link.close()


def udp_agent(**kwargs) -> tuple[AgentThread, str]:
    link = A.UdpLink("127.0.0.1", 0)
    return AgentThread(link, **kwargs), f"udp://127.0.0.1:{link.address[1]}"


def start_sim_process(tmp_path, limit=120):
    """`covcli sim-robot` as its own process; returns (process, url)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "covcli", "sim-robot", "--udp", "127.0.0.1:0", "--speedup", str(SPEEDUP),
         "--duration", str(limit), "--quiet", "--insecure"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    ready, _, _ = select.select([proc.stdout], [], [], 30)
    assert ready, "sim-robot did not start"
    line = proc.stdout.readline().strip()
    assert line.startswith("listening on udp://127.0.0.1:"), line
    return proc, line.removeprefix("listening on ")


def test_full_mission_three_udp_robots_and_one_serial(tmp_path, run_cli, arena_four):
    traj_file = tmp_path / "trajectory.json"
    save_artefact(arena_four, traj_file)
    procs = [start_sim_process(tmp_path) for _ in range(3)]
    master, slave = os.openpty()
    tty.setraw(slave)
    serial_link = A.SerialLink(fd=master)
    try:
        with AgentThread(serial_link):
            log = tmp_path / "track.mcap"
            args = [
                "track",
                traj_file,
                "--log",
                log,
                "--log-rosbag2",
                tmp_path / "bag",
                "--json",
                "--insecure",
            ]
            for i, (_, url) in enumerate(procs):
                args += ["--robot", f"{i}={url}"]
            args += ["--robot", f"3=serial://{os.ttyname(slave)}?baud=115200"]
            result = run_cli(*args)
    finally:
        for proc, _ in procs:
            proc.terminate()
            proc.wait(10)
        os.close(slave)
    assert result.exit_code == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["ok"]
    for r in summary["robots"]:
        assert r["state"] == "done" and r["completion"] == 1.0
        assert r["checksum"] == r["robot_checksum"]
        # real time gives RMS 0.2 cm, max 1.1 cm (benchmarks/track_mission.py). At 10x speed a
        # control step that comes s seconds late (thread scheduling on a loaded machine, the host
        # and one agent share this process) adds about 0.1 m/s * 10 * s to the max: a 50 ms stall in
        # a full CI run gave 5.1 cm once (RMS 0.40 cm). The RMS is the tracking check; the max
        # bound only catches a controller that loses the path
        assert r["rms_error"] < 0.01 and r["max_error"] < 0.08, r
    topics = read_summary(log)["topics"]
    for i in range(4):
        assert topics[f"/robot_{i}/pose"]["messages"] >= 10
        assert topics[f"/robot_{i}/reference"]["messages"] == topics[f"/robot_{i}/pose"]["messages"]
    assert topics["/track/frames"]["messages"] > 100 and topics["/paths"]["messages"] == 1
    # the same poses in the rosbag2, as ROS 2 reads them
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([tmp_path / "bag"], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        bag = {c.topic: (c.msgtype, c.msgcount) for c in reader.connections}
        first = next(
            reader.messages(connections=[c for c in reader.connections if c.topic == "/robot_0/pose"])
        )
        pose = reader.deserialize(first[2], first[0].msgtype)
    assert bag["/tf"] == ("tf2_msgs/msg/TFMessage", topics["/tf"]["messages"])
    for i in range(4):
        for kind in ("pose", "reference"):
            name = f"/robot_{i}/{kind}"
            assert bag[name] == ("geometry_msgs/msg/PoseStamped", topics[name]["messages"])
    assert pose.header.frame_id == "map" and abs(pose.pose.orientation.w) <= 1.0


class LossyRelay:
    """UDP relay host <-> robot on 127.0.0.1 that drops, corrupts, duplicates and reorders frames
    (seeded), or cuts the link altogether when ``cut`` is set."""

    def __init__(self, robot_port, seed=1, drop=0.2, corrupt=0.1, duplicate=0.1, reorder=0.1, limit=120.0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.robot = ("127.0.0.1", robot_port)
        self.host = None
        self.rng = random.Random(seed)
        self.p = (drop, corrupt, duplicate, reorder)
        self.held = {}
        self.sent_by_host = set()
        self.cut = None  # time the link was cut
        self.counts = {"dropped": 0, "corrupted": 0, "duplicated": 0, "reordered": 0}
        self.running = True
        self.deadline = time.monotonic() + limit
        self.thread = threading.Thread(target=self.run, daemon=True)

    @property
    def url(self):
        return f"udp://127.0.0.1:{self.sock.getsockname()[1]}"

    def run(self):
        while self.running and time.monotonic() < self.deadline:
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            data, addr = self.sock.recvfrom(65536)
            to = self.robot if addr != self.robot else self.host
            if addr != self.robot:
                self.host = addr
                self.sent_by_host.add(data)
            if to is None or self.cut is not None:
                continue
            drop, corrupt, duplicate, reorder = self.p
            r = self.rng.random()
            if r < drop:
                self.counts["dropped"] += 1
                continue
            if r < drop + corrupt:
                damaged = bytearray(data)
                damaged[self.rng.randrange(len(damaged))] ^= 1 << self.rng.randrange(8)
                data = bytes(damaged)
                self.counts["corrupted"] += 1
            elif r < drop + corrupt + duplicate:
                self.sock.sendto(data, to)
                self.counts["duplicated"] += 1
            elif r < drop + corrupt + duplicate + reorder and to not in self.held:
                self.held[to] = data  # goes out after the next frame the same way
                self.counts["reordered"] += 1
                continue
            self.sock.sendto(data, to)
            late = self.held.pop(to, None)
            if late is not None:
                self.sock.sendto(late, to)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.running = False
        self.thread.join(5.0)
        self.sock.close()


def test_mission_through_a_lossy_link(arena_one):
    robot, _ = udp_agent(speedup=40.0)
    with robot, LossyRelay(robot.link.address[1], seed=3) as relay:
        host = Host(arena_one, {0: relay.url}, link_timeout=2.0)
        result = host.run()
    assert result.ok, result.reason
    r = result.robots[0]
    assert r.state == "done" and r.checksum == r.robot_checksum and r.knots > P.KNOTS_PER_CHUNK  # 2+ chunks
    assert min(relay.counts.values()) > 0, relay.counts
    counts = robot.agent.counts
    assert counts["tag"] > 0 and counts["stale"] > 0
    # everything the robot acted on is a frame the host sent, intact, in increasing order
    originals = set()
    for frame in relay.sent_by_host:
        with contextlib.suppress(P.FrameError):
            originals.add(P.decode_frame(frame))
    seqs = [s for _, s, _ in robot.acted]
    assert seqs == sorted(set(seqs))
    sent = {(o[0], o[3]): o[4] for o in originals}
    for msg_type, seq, payload in robot.acted:
        original = sent[(msg_type, seq)]  # KeyError: acted on a frame the host never sent
        assert payload == (original if msg_type == P.TRAJ_CHUNK else P.json_payload(json.loads(original)))
    assert result.robots[0].dropped["host"]["tag"] > 0


def test_robots_hold_their_pose_and_heading_during_waits():
    # two robots at 0.4 m cells kept 0.1 m further apart than touching: robot 1 waits 6.75 s at
    # t = 13.8 s (issue 15); the simulated robots must stand still, facing the same way, meanwhile
    # (within 2 cm and 3 degrees: the tracking error they arrive with)
    from covcli.divide import random_starts

    mm = movement_map(load_map(ARENA), cell_size=0.4)
    traj = trajectory(plan(divide(mm, random_starts(mm, 2, 7)), planner="greedy"), speed=0.2, dt=0.05, max_turn_rate=90.0,
                      clearance=0.1)  # fmt: skip
    (wait,) = [w for w in traj.waits if w.duration > 5]
    # 10x, as the full mission: at 40x the two agent threads and the host of one process fell
    # behind in a loaded CI run and a robot lost its path (0.57 m)
    agents = [udp_agent(speedup=SPEEDUP) for _ in traj.robots]
    seen = []
    with contextlib.ExitStack() as stack:
        for agent, _ in agents:
            agent.agent.status_period = 1 / 50  # 5 statuses a mission second at 10x
            stack.enter_context(agent)
        host = Host(traj, {i: url for i, (_, url) in enumerate(agents)}, link_timeout=2.0)
        on_status = host.on_status
        host.on_status = lambda robot, m: (seen.append((robot.index, dict(m))), on_status(robot, m))
        result = host.run()
    assert result.ok, result.reason
    assert all(r.state == "done" for r in result.robots)
    during = [m for i, m in seen if i == wait.robot and m.get("state") == "running"
              and wait.time + 0.5 < m["t"] < wait.time + wait.duration - 0.2]  # fmt: skip
    assert len(during) >= 5
    for m in during:
        assert math.hypot(m["x"] - wait.x, m["y"] - wait.y) < 0.02, m
        assert abs((m["heading"] - wait.heading + 180) % 360 - 180) < 3.0, m


def test_cut_link_stops_the_robot_within_the_watchdog_time(arena_four):
    # two robots; robot 1's link is cut while both run: it stops by its watchdog, robot 0 is
    # stopped by the host
    two = arena_four.model_copy(update={"robots": arena_four.robots[:2]})
    robot0, url0 = udp_agent()
    robot1, _ = udp_agent()
    with (
        robot0,
        robot1,
        LossyRelay(robot1.link.address[1], drop=0, corrupt=0, duplicate=0, reorder=0) as relay,
    ):

        def cut_when_running(host):
            if relay.cut is None and robot1.agent.state == A.RUNNING and robot1.agent.mission_t > 3.0:
                relay.cut = time.monotonic()

        host = Host(two, {0: url0, 1: relay.url}, link_timeout=1.0, progress=cut_when_running)
        result = host.run()
        stopped_at = robot1.sim.stopped_at
    assert not result.ok and "robot 1" in result.reason and "stopped answering" in result.reason
    assert relay.cut is not None and stopped_at is not None
    delay = stopped_at - relay.cut
    watchdog = robot1.agent.watchdog
    assert watchdog - 0.15 <= delay <= watchdog + 0.15, delay  # the last heartbeat was < 0.1 s before the cut
    assert robot1.agent.state == A.FAULT and "watchdog" in robot1.agent.stop_reason
    assert robot0.agent.state == A.STOPPED and not robot0.sim.moving or robot0.sim.target == (0.0, 0.0)


# --------------------------------------------------------------------------------------- bad input


@pytest.fixture
def one_robot_file(tmp_path, arena_one):
    path = tmp_path / "one.json"
    save_artefact(arena_one, path)
    return path


def free_udp_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.mark.parametrize(
    "robots, message",
    [
        (["0=udp://127.0.0.1"], "malformed robot URL"),
        (["0=udp://127.0.0.1:99999"], "malformed robot URL"),
        (["0=tcp://127.0.0.1:9000"], "malformed robot URL"),
        (["0=serial:///dev/ttyUSB0?baud=12"], "baud must be one of"),
        (["0=serial:///dev/ttyUSB0?speed=9600"], "unknown option"),
        (["zero=udp://127.0.0.1:9000"], "expected INDEX=URL"),
        (
            ["0=udp://127.0.0.1:9000", "1=udp://127.0.0.1:9001"],
            "the trajectory has robots 0, but --robot gives 0, 1",
        ),
        (["0=udp://127.0.0.1:9000", "0=udp://127.0.0.1:9001"], "given twice"),
        (["1=udp://127.0.0.1:9000"], "the trajectory has robots 0"),
        (["0=serial:///dev/covcli-no-such-device"], "cannot open the serial device"),
    ],
)
def test_track_bad_input(run_cli, one_robot_file, tmp_path, robots, message):
    args = ["track", one_robot_file, "--log", tmp_path / "log.mcap", "--connect-timeout", "0.5", "--insecure"]
    for r in robots:
        args += ["--robot", r]
    result = run_cli(*args)
    assert result.exit_code == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert "Traceback" not in result.stderr


def test_track_unreachable_robot(run_cli, one_robot_file):
    result = run_cli(
        "track", one_robot_file, "--robot", f"0=udp://127.0.0.1:{free_udp_port()}", "--connect-timeout", "0.5",
        "--insecure",
    )  # fmt: skip
    assert result.exit_code == 1 and "robot 0 at udp://127.0.0.1:" in result.stderr
    assert "does not answer" in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_track_wrong_kind_of_artefact(run_cli, tmp_path):
    mm = movement_map(load_map(ARENA), cell_size=0.6)
    save_artefact(mm, tmp_path / "mm.json")
    result = run_cli("track", tmp_path / "mm.json", "--robot", "0=udp://127.0.0.1:9000", "--insecure")
    assert result.exit_code == 1 and "covcli.trajectory" in result.stderr


def test_robot_of_another_protocol_version_is_refused(run_cli, one_robot_file):
    robot, url = udp_agent(version=3)
    with robot:
        result = run_cli(
            "track", one_robot_file, "--robot", f"0={url}", "--connect-timeout", "1", "--insecure"
        )
    assert result.exit_code == 1
    assert "robot 0 at udp://127.0.0.1:" in result.stderr and "protocol version 3" in result.stderr
    assert robot.agent.state == A.IDLE and not robot.sim.moving


def test_agent_refuses_a_host_of_another_version():
    link = A.UdpLink("127.0.0.1", 0)
    robot = AgentThread(link)
    host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    host.bind(("127.0.0.1", 0))
    host.settimeout(2.0)
    with robot:
        host.sendto(
            P.encode_frame(P.HELLO, 0, 1, P.json_payload({"nonce": "0" * 16}), version=3), link.address
        )
        reply = host.recv(2048)
        host.sendto(_v1_frame(P.HELLO, 0, 1, P.json_payload({"session": "x"})), link.address)
        reply_v1 = host.recv(2048)
    host.close()
    for got, version in ((reply, 3), (reply_v1, 1)):
        msg_type, _, _, _, payload = P.decode_frame(got, b"", P.ROBOT)
        m = json.loads(payload)
        assert msg_type == P.ERROR and m["code"] == "version" and m["got"] == version and m["speaks"] == [2]
    assert robot.agent.session is None  # nothing was acted on


def test_a_started_robot_is_stopped_when_another_fails(arena_four):
    # robot 0 runs; robot 1 faults at once (it refuses to follow: a trajectory far from its pose
    # makes its error pass --max-error): every robot is stopped
    two = arena_four.model_copy(update={"robots": arena_four.robots[:2]})
    robot0, url0 = udp_agent()
    robot1, url1 = udp_agent(latency=0.5)  # half a second of motor latency: a large error at the first turn
    with robot0, robot1:
        host = Host(two, {0: url0, 1: url1}, max_error=0.01)
        result = host.run()
    assert not result.ok and "more than --max-error 1.0 cm" in result.reason
    assert robot0.agent.state == A.STOPPED and robot1.agent.state == A.STOPPED
    assert robot0.sim.target == (0.0, 0.0) and robot1.sim.target == (0.0, 0.0)


# ------------------------------------------------------------------------------------ robot side


def test_robot_agent_imports_nothing_from_covcli():
    text = AGENT_FILE.read_text()
    assert "covcli." not in "\n".join(
        line for line in text.splitlines() if line.lstrip().startswith(("import", "from"))
    )
    # compiles as Python 3.6 grammar (the JetBot images' Python)
    import ast

    ast.parse(text, feature_version=(3, 6))


def python36() -> str | None:
    found = shutil.which("python3.6")
    candidates = [found] if found else []
    candidates += sorted(str(p) for p in Path.home().glob(".pyenv/versions/3.6*/bin/python3.6"))
    for c in candidates:
        try:
            if subprocess.run([c, "--version"], capture_output=True, timeout=10).returncode == 0:
                return c
        except (OSError, subprocess.TimeoutExpired):
            continue
    return None


def test_robot_agent_file_runs_a_mission_on_python_3_6(arena_one, tmp_path):
    exe = python36()
    if exe is None:
        pytest.skip(
            "no Python 3.6 interpreter on this machine (the file still compiles as 3.6 grammar above)"
        )
    port = free_udp_port()
    copy = tmp_path / "robot_agent.py"  # as on a robot: the file alone, away from covcli
    shutil.copy(AGENT_FILE, copy)
    key = tmp_path / "robot.key"
    key.write_text("a shared secret of the lab's robots\n")
    proc = subprocess.Popen([exe, str(copy), "--udp", f"127.0.0.1:{port}", "--motors", "none", "--speedup", "40",
                             "--key-file", str(key)], stderr=subprocess.PIPE, text=True, cwd=tmp_path)  # fmt: skip
    try:
        ready, _, _ = select.select([proc.stderr], [], [], 20)
        assert ready and "listening on" in proc.stderr.readline()
        keys = {0: b"a shared secret of the lab's robots"}
        result = Host(arena_one, {0: f"udp://127.0.0.1:{port}"}, keys=keys).run()
    finally:
        proc.terminate()
        proc.wait(10)
    assert result.ok, result.reason
    # RMS is the tracking check. At 40x a control step that comes s seconds late adds about
    # 0.1 m/s * 40 * s to the max (CI on a loaded machine saw 2.0 and 3.1 cm), so the max bound
    # only catches a controller that loses the path
    r = result.robots[0]
    assert r.state == "done" and r.rms_error < 0.01 and r.max_error < 0.1, r


def test_ctrl_c_stops_every_robot_and_closes_the_log(tmp_path, arena_four):
    import signal

    two = arena_four.model_copy(update={"robots": arena_four.robots[:2]})
    traj_file = tmp_path / "two.json"
    save_artefact(two, traj_file)
    robot0, url0 = udp_agent()
    robot1, url1 = udp_agent()
    log = tmp_path / "track.mcap"
    with robot0, robot1:
        proc = subprocess.Popen([sys.executable, "-m", "covcli", "track", str(traj_file), "--insecure", "--robot", f"0={url0}",
                                 "--robot", f"1={url1}", "--log", str(log)],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)  # fmt: skip
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not (robot0.agent.state == robot1.agent.state == A.RUNNING):
            time.sleep(0.05)
        assert robot0.agent.state == A.RUNNING
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=20)
        states = robot0.agent.state, robot1.agent.state
    assert proc.returncode == 130 and "interrupted" in err and "Traceback" not in err, err
    assert states == (A.STOPPED, A.STOPPED)
    assert read_summary(log)["topics"]["/robot_0/pose"]["messages"] > 0  # a complete, readable file


def test_motion_capture_poses():
    mocap = A.MocapPose(("127.0.0.1", 0), robot=1)
    feed = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    address = mocap.sock.getsockname()
    try:
        assert mocap.read() is None  # nothing yet
        feed.sendto(b'{"robot": 0, "x": 9, "y": 9, "heading": 0}', address)  # another robot
        feed.sendto(b"not json", address)
        feed.sendto(b'{"robot": 1, "x": 1.5, "y": -0.5, "heading": 90}', address)
        deadline = time.monotonic() + 2
        pose = None
        while pose is None and time.monotonic() < deadline:
            pose = mocap.read()
            time.sleep(0.01)
        assert pose == (1.5, -0.5, math.pi / 2)
        mocap.stamp -= 1.0  # a pose older than max_age counts as lost
        assert mocap.read() is None
    finally:
        feed.close()
        mocap.sock.close()


def test_agent_serial_link_opens_a_device_by_path():
    master, slave = os.openpty()
    link = A.SerialLink(os.ttyname(slave), 115200)  # the robot side opens the device itself (termios)
    try:
        out = P.encode_frame(P.STATUS, 2, 7, b'{"state":"idle"}')
        link.send(out)
        ready, _, _ = select.select([master], [], [], 2)
        assert ready
        got = P.StreamDeframer().feed(os.read(master, 4096))
        assert [P.decode_frame(g, b"", P.HOST) for g in got] == [P.decode_frame(out)]
        into = P.encode_frame(P.HEARTBEAT, 2, 8, b'{"state":"x"}')
        os.write(master, b"\x00" + P.cobs_encode(into) + b"\x00")
        ready, _, _ = select.select([link], [], [], 2)
        assert ready and [d for d, _ in link.receive()] == [into]
        with pytest.raises(ValueError, match="unsupported baud"):
            A.SerialLink(os.ttyname(slave), 12345)
    finally:
        link.close()
        os.close(slave)
        os.close(master)
