#!/usr/bin/env python3
"""covcli robot agent: receives a reference trajectory from ``covcli track`` and follows it.

One file, Python >= 3.6, standard library only, so it can be copied to a robot (a JetBot image
has Python 3.6) and started with::

    python3 robot_agent.py --udp 0.0.0.0:9000 --key-file robots.key      # UDP, pose from odometry
    python3 robot_agent.py --serial /dev/ttyTHS1 --baud 115200 --key-file robots.key   # serial link
    python3 robot_agent.py --udp 0.0.0.0:9000 --mocap-udp 0.0.0.0:9100 --key-file robots.key   # motion capture
    python3 robot_agent.py --udp 0.0.0.0:9000 --motors none --insecure   # dry run: no motors, no key

The wire protocol is described in docs/protocol.md; this file holds its one implementation
(``covcli.track.protocol`` re-exports it for the host). Parts, top to bottom: frames (CRC32,
COBS), trajectories (knots, interpolation, checksum), the tracking controller, motors and pose
sources (small replaceable interfaces), links (UDP, serial), the agent (state machine, watchdog)
and the command line.
"""

import argparse
import contextlib
import hashlib
import hmac
import json
import math
import os
import select
import socket
import struct
import sys
import time
import zlib

AGENT_VERSION = "0.1.0"

# ----------------------------------------------------------------------------------------- frames

#: The protocol version this file speaks. A frame's first byte is its version.
PROTOCOL_VERSION = 2

# message types
HELLO = 1  # host -> robot: {"nonce", "robot", "host"}
HELLO_REPLY = 2  # robot -> host: {"nonce", "robot_nonce", "ack", "robot", "agent", "clock", "state"}
TRAJ_BEGIN = 3  # host -> robot: {"traj", "knots", "chunks", "sha256"}
TRAJ_CHUNK = 4  # host -> robot: binary, see pack_chunk
TRAJ_END = 5  # host -> robot: {"traj"}
TRAJ_STATE = 6  # robot -> host: {"traj", "complete", "missing", "sha256"}
START = 7  # host -> robot: {"traj", "start_at"} (robot clock, seconds)
STOP = 8  # host -> robot: {} (stop the motors, stay ready)
ESTOP = 9  # host -> robot: {} (stop the motors, refuse to start until a new trajectory)
HEARTBEAT = 10  # both ways: {"state"}
STATUS = 11  # robot -> host: see Agent.status
ACK = 12  # robot -> host: {"ack": seq, "type": type, "ok": bool, "info": str}
ERROR = 13  # robot -> host: {"code", "message", ...}

MESSAGE_NAMES = {
    HELLO: "hello", HELLO_REPLY: "hello_reply", TRAJ_BEGIN: "traj_begin", TRAJ_CHUNK: "traj_chunk",
    TRAJ_END: "traj_end", TRAJ_STATE: "traj_state", START: "start", STOP: "stop", ESTOP: "estop",
    HEARTBEAT: "heartbeat", STATUS: "status", ACK: "ack", ERROR: "error",
}  # fmt: skip

#: version u8, type u8, robot id u16, session u64, sequence u32, payload length u16 (little-endian)
HEADER = struct.Struct("<BBHQIH")
#: HMAC-SHA256 of the frame, truncated: 128 bits, as RFC 2104 allows (at least half the hash)
TAG_SIZE = 16
MAX_PAYLOAD = 1400  # one frame per UDP datagram, under a 1500-byte MTU
#: Who sent a frame; part of what the tag covers, so a robot's frame reflected back is refused.
HOST, ROBOT = b"H", b"R"
#: The version-1 frame, only to recognise a robot or host of that version (CRC32 at the end).
_V1_HEADER, _V1_CRC = struct.Struct("<BBHIH"), struct.Struct("<I")


class FrameError(ValueError):
    """A frame that must be dropped (the reason is the message)."""


class VersionError(FrameError):
    """A frame of a protocol version this side does not speak."""

    def __init__(self, version):
        FrameError.__init__(self, f"protocol version {version}")
        self.version = version


def _tag(key, sender, body):
    return hmac.new(key, sender + body, hashlib.sha256).digest()[:TAG_SIZE]


def encode_frame(msg_type, robot, seq, payload, session=0, key=b"", sender=HOST, version=PROTOCOL_VERSION):
    """The bytes of one frame: header, payload, and the HMAC-SHA256 tag of both under ``key``
    (with the empty key of ``--insecure`` the tag is only a checksum: anyone can make it)."""
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(payload)} bytes is over {MAX_PAYLOAD}")
    body = HEADER.pack(version, msg_type, robot, session, seq & 0xFFFFFFFF, len(payload)) + payload
    return body + _tag(key, sender, body)


def decode_frame(data, key=b"", sender=HOST):
    """(type, robot, session, seq, payload) of a frame ``sender`` made with ``key``; FrameError if
    it is damaged or its tag is not ``key``'s, VersionError if it is of another protocol version
    (the version byte is read before anything else)."""
    if len(data) < 1:
        raise FrameError("empty frame")
    if data[0] != PROTOCOL_VERSION:
        if data[0] == 1 and _v1_intact(data):
            raise VersionError(1)
        if data[0] > PROTOCOL_VERSION and len(data) >= HEADER.size + TAG_SIZE:
            raise VersionError(data[0])  # a newer format this side cannot check: say so
        raise FrameError("bad tag")
    if len(data) < HEADER.size + TAG_SIZE:
        raise FrameError("truncated frame")
    version, msg_type, robot, session, seq, length = HEADER.unpack_from(data, 0)
    if len(data) != HEADER.size + length + TAG_SIZE:
        raise FrameError("length mismatch")
    body = bytes(data[: len(data) - TAG_SIZE])
    if not hmac.compare_digest(_tag(key, sender, body), bytes(data[len(data) - TAG_SIZE :])):
        raise FrameError("bad tag")
    if msg_type not in MESSAGE_NAMES:
        raise FrameError(f"unknown message type {msg_type}")
    return msg_type, robot, session, seq, body[HEADER.size :]


def _v1_intact(data):
    if len(data) < _V1_HEADER.size + _V1_CRC.size:
        return False
    (crc,) = _V1_CRC.unpack_from(data, len(data) - _V1_CRC.size)
    return zlib.crc32(bytes(data[: len(data) - _V1_CRC.size])) & 0xFFFFFFFF == crc


def new_nonce():
    """Eight random bytes as hex: each side's contribution to a session."""
    return os.urandom(8).hex()


def session_id(key, host_nonce, robot_nonce):
    """The session both sides derive from the hello's and the reply's nonces (never 0, which
    marks a hello): fresh for every hello, so frames captured in another session never fit."""
    try:
        material = bytes.fromhex(host_nonce) + bytes.fromhex(robot_nonce)
    except (TypeError, ValueError):
        raise FrameError("bad nonce") from None
    digest = hmac.new(key, b"session" + material, hashlib.sha256).digest()
    return int.from_bytes(digest[:8], "little") | 1


def read_key_file(path):
    """The shared key in a key file: its bytes without surrounding white space, at least 16."""
    import stat

    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))  # a FIFO must not block here
    with os.fdopen(fd, "rb") as f:
        if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
            raise ValueError(f"{path}: a key file must be a regular file")
        key = f.read(4097).strip()
    if len(key) < 16:
        raise ValueError(f"{path}: a key file must hold at least 16 bytes (e.g. 32 random bytes as base64)")
    if len(key) > 4096:
        raise ValueError(f"{path}: a key file holds at most 4096 bytes")
    return key


def json_payload(obj):
    return json.dumps(obj, separators=(",", ":"), sort_keys=True).encode("utf-8")


def parse_json_payload(payload):
    try:
        obj = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise FrameError("payload is not JSON") from None
    if not isinstance(obj, dict):
        raise FrameError("payload is not a JSON object")
    return obj


def cobs_encode(data):
    """Consistent Overhead Byte Stuffing: the bytes without any 0x00 (add the 0x00 delimiter)."""
    out = bytearray()
    block = bytearray()
    for byte in bytearray(data):
        if byte == 0:
            out.append(len(block) + 1)
            out += block
            block = bytearray()
        else:
            block.append(byte)
            if len(block) == 254:
                out.append(255)
                out += block
                block = bytearray()
    out.append(len(block) + 1)
    out += block
    return bytes(out)


def cobs_decode(data):
    """Inverse of cobs_encode (without the delimiter); FrameError on malformed input."""
    out = bytearray()
    data = bytearray(data)
    i = 0
    n = len(data)
    while i < n:
        code = data[i]
        if code == 0:
            raise FrameError("zero byte inside a COBS frame")
        end = i + code
        if end > n:
            raise FrameError("truncated COBS block")
        block = data[i + 1 : end]
        if 0 in block:
            raise FrameError("zero byte inside a COBS frame")
        out += block
        i = end
        if code != 255 and i < n:
            out.append(0)
    return bytes(out)


class StreamDeframer:
    """Splits a serial byte stream into COBS frames at 0x00 delimiters."""

    def __init__(self, limit=4 * MAX_PAYLOAD):
        self.buffer = bytearray()
        self.limit = limit
        self.dropped = 0

    def feed(self, data):
        """The decoded (still CRC-unchecked) frames completed by ``data``."""
        self.buffer += data
        frames = []
        while True:
            end = self.buffer.find(b"\x00")
            if end < 0:
                if len(self.buffer) > self.limit:  # garbage without a delimiter: resynchronise
                    self.buffer = bytearray()
                    self.dropped += 1
                return frames
            chunk = bytes(self.buffer[:end])
            del self.buffer[: end + 1]
            if not chunk:
                continue
            try:
                frames.append(cobs_decode(chunk))
            except FrameError:
                self.dropped += 1


# ----------------------------------------------------------------------------------- trajectories

#: One knot: t (s), x (m), y (m), heading (degrees, unwrapped) as little-endian doubles.
KNOT = struct.Struct("<dddd")
#: Chunk header: trajectory id u32, chunk index u32, knot count u16.
CHUNK_HEADER = struct.Struct("<IIH")
KNOTS_PER_CHUNK = (MAX_PAYLOAD - CHUNK_HEADER.size) // KNOT.size


def pack_chunk(traj_id, index, knots):
    return CHUNK_HEADER.pack(traj_id, index, len(knots)) + b"".join(KNOT.pack(*k) for k in knots)


def unpack_chunk(payload):
    if len(payload) < CHUNK_HEADER.size:
        raise FrameError("truncated chunk")
    traj_id, index, count = CHUNK_HEADER.unpack_from(payload, 0)
    if len(payload) != CHUNK_HEADER.size + count * KNOT.size:
        raise FrameError("chunk length mismatch")
    knots = [KNOT.unpack_from(payload, CHUNK_HEADER.size + i * KNOT.size) for i in range(count)]
    for k in knots:
        if not all(math.isfinite(v) for v in k):
            raise FrameError("non-finite knot")
    return traj_id, index, knots


def knots_sha256(knots):
    """The trajectory checksum: sha256 of the packed knots, in order."""
    h = hashlib.sha256()
    for k in knots:
        h.update(KNOT.pack(*k))
    return h.hexdigest()


def wrap_deg(a):
    return (a + 180.0) % 360.0 - 180.0


class Reference:
    """A piecewise-linear reference (t, x, y, heading) through the knots; after the last knot the
    robot holds the last pose. Velocities are those of the segment (its feed-forward)."""

    def __init__(self, knots):
        if not knots:
            raise ValueError("a trajectory needs at least one knot")
        for a, b in zip(knots, knots[1:]):
            if b[0] < a[0]:
                raise ValueError("knot times must not decrease")
        self.knots = [tuple(float(v) for v in k) for k in knots]
        self.duration = self.knots[-1][0]
        self._i = 0

    def at(self, t):
        """(x, y, heading_rad, v, w): pose and feed-forward speed (m/s) and turn rate (rad/s)."""
        k = self.knots
        if t >= self.duration or len(k) == 1:
            x, y, h = k[-1][1], k[-1][2], k[-1][3]
            return x, y, math.radians(h), 0.0, 0.0
        if t <= k[0][0]:
            return k[0][1], k[0][2], math.radians(k[0][3]), 0.0, 0.0
        i = self._i if k[self._i][0] <= t else 0  # time only moves forward: resume the scan
        while i + 1 < len(k) and k[i + 1][0] <= t:
            i += 1
        self._i = i
        a, b = k[i], k[i + 1]
        span = b[0] - a[0]
        f = (t - a[0]) / span if span > 0 else 1.0
        x = a[1] + f * (b[1] - a[1])
        y = a[2] + f * (b[2] - a[2])
        h = a[3] + f * (b[3] - a[3])
        v = w = 0.0
        if span > 0:
            dx, dy = (b[1] - a[1]) / span, (b[2] - a[2]) / span
            hr = math.radians(h)
            v = dx * math.cos(hr) + dy * math.sin(hr)  # signed speed along the heading
            w = math.radians(b[3] - a[3]) / span
        return x, y, math.radians(h), v, w


# -------------------------------------------------------------------------------------- controller


class TrackingController:
    """A unicycle tracking law (Kanayama et al., 1990) with feed-forward from the reference.

    With the pose error in the robot's frame (ex ahead, ey to the left, eh in heading):
        v = v_ref cos(eh) + kx ex
        w = w_ref + v_ref ky ey + kh sin(eh)
    then both limited, and the turn kept when the wheels saturate (w first, then v). The heading
    term does not scale with v_ref, so turns in place are tracked too. The gains were tuned on the
    simulator at 0.1 m/s with 20 Hz control; docs/protocol.md gives the measured errors.
    """

    def __init__(self, kx=3.0, ky=400.0, kh=6.0, wheel_base=0.12, max_wheel_speed=0.3):
        self.kx, self.ky, self.kh = kx, ky, kh
        self.wheel_base = wheel_base
        self.max_wheel_speed = max_wheel_speed

    def command(self, pose, ref):
        """Wheel speeds (left, right) in m/s for pose (x, y, heading_rad) and reference ref
        (x, y, heading_rad, v, w)."""
        x, y, h = pose
        xr, yr, hr, vr, wr = ref
        c, s = math.cos(h), math.sin(h)
        ex = c * (xr - x) + s * (yr - y)
        ey = -s * (xr - x) + c * (yr - y)
        eh = math.atan2(math.sin(hr - h), math.cos(hr - h))
        v = vr * math.cos(eh) + self.kx * ex
        w = wr + vr * self.ky * ey + self.kh * math.sin(eh)
        vmax = self.max_wheel_speed
        wmax = 2.0 * vmax / self.wheel_base
        w = max(-wmax, min(wmax, w))
        room = vmax - abs(w) * self.wheel_base / 2.0  # what the turn leaves for driving
        v = max(-room, min(room, v))
        half = w * self.wheel_base / 2.0
        return v - half, v + half


# ------------------------------------------------------------------------------ motors and poses


class Motors:
    """The motor interface: ``set_motors(left, right)`` with values in [-1, 1] (full speed
    backwards to full speed forwards), ``stop()``. Replace it to drive other hardware."""

    def set_motors(self, left, right):
        raise NotImplementedError

    def stop(self):
        self.set_motors(0.0, 0.0)


class NoMotors(Motors):
    """Dry run: remembers the last command, drives nothing."""

    def __init__(self):
        self.last = (0.0, 0.0)

    def set_motors(self, left, right):
        self.last = (left, right)


class JetBotMotors(Motors):
    """NVIDIA JetBot: jetbot.Robot().set_motors(left, right) (imported only when used)."""

    def __init__(self):
        from jetbot import Robot  # the JetBot image provides it

        self.robot = Robot()

    def set_motors(self, left, right):
        self.robot.set_motors(left, right)

    def stop(self):
        self.robot.stop()


class OdometryPose:
    """Dead reckoning from the commanded wheel speeds (no encoders on a stock JetBot): the pose
    follows the commands exactly, so it measures nothing; use motion capture on a real robot."""

    def __init__(self, wheel_base, clock, start=(0.0, 0.0, 0.0)):
        self.wheel_base = wheel_base
        self.clock = clock
        self.x, self.y, self.h = start
        self.left = self.right = 0.0
        self.t = None

    def reset(self, pose):
        self.x, self.y, self.h = pose
        self.t = self.clock()

    def wheels(self, left, right):
        self.read()
        self.left, self.right = left, right

    def read(self):
        now = self.clock()
        if self.t is not None:
            dt = now - self.t
            v = (self.left + self.right) / 2.0
            w = (self.right - self.left) / self.wheel_base
            self.x += v * dt * math.cos(self.h + w * dt / 2.0)
            self.y += v * dt * math.sin(self.h + w * dt / 2.0)
            self.h += w * dt
        self.t = now
        return self.x, self.y, self.h


class MocapPose:
    """Poses from a motion-capture bridge, as UDP datagrams of one JSON object each:
    ``{"robot": 0, "x": 1.25, "y": -0.5, "heading": 90.0}`` (metres, degrees, map frame).
    Datagrams for other robots or malformed ones are ignored; a pose older than ``max_age``
    seconds counts as lost (the agent then stops)."""

    def __init__(self, bind, robot, max_age=0.3):
        host, port = bind
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.robot = robot
        self.max_age = max_age
        self.pose = None
        self.stamp = 0.0

    def reset(self, pose):
        pass

    def wheels(self, left, right):
        pass

    def read(self):
        while True:
            try:
                data = self.sock.recv(2048)
            except (BlockingIOError, InterruptedError):
                break
            try:
                m = json.loads(data.decode("utf-8"))
                if m.get("robot") == self.robot:
                    pose = (float(m["x"]), float(m["y"]), math.radians(float(m["heading"])))
                    if all(math.isfinite(v) for v in pose):
                        self.pose, self.stamp = pose, time.monotonic()
            except (ValueError, KeyError, TypeError, AttributeError):
                continue
        if self.pose is None or time.monotonic() - self.stamp > self.max_age:
            return None
        return self.pose


# ------------------------------------------------------------------------------------------ links


class UdpLink:
    """One frame per datagram; replies go to the address the last valid host frame came from."""

    def __init__(self, host, port, sock=None):
        self.sock = sock or socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if sock is None:
            self.sock.bind((host, port))
        self.sock.setblocking(False)
        self.peer = None
        self._last_from = None

    @property
    def address(self):
        return self.sock.getsockname()

    def fileno(self):
        return self.sock.fileno()

    def receive(self):
        frames = []
        while True:
            try:
                data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                return frames
            except ConnectionError:  # an ICMP error for an earlier send
                continue
            frames.append((data, addr))

    def accept_peer(self, addr):
        self.peer = addr

    def send(self, frame):
        if self.peer is not None:
            self.send_to(frame, self.peer)

    def send_to(self, frame, addr):
        """Answer one address (a hello) without making it the peer."""
        with contextlib.suppress(OSError):
            self.sock.sendto(frame, addr)

    def close(self):
        self.sock.close()


class SerialLink:
    """COBS frames delimited by 0x00 over a serial device, opened with termios (no pyserial)."""

    def __init__(self, path=None, baud=115200, fd=None):
        if fd is None:
            import termios
            import tty

            speed = getattr(termios, f"B{baud}", None)
            if speed is None:
                raise ValueError(f"unsupported baud rate {baud}")
            fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
            try:
                tty.setraw(fd)
                attrs = termios.tcgetattr(fd)
                attrs[4] = attrs[5] = speed
                termios.tcsetattr(fd, termios.TCSANOW, attrs)
            except BaseException:
                os.close(fd)
                raise
        else:
            os.set_blocking(fd, False)
        self.fd = fd
        self.deframer = StreamDeframer()
        self.address = path or f"fd {fd}"

    def fileno(self):
        return self.fd

    def receive(self):
        frames = []
        while True:
            try:
                data = os.read(self.fd, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # the other end of a pty went away
                break
            if not data:
                break
            frames.extend((f, None) for f in self.deframer.feed(data))
        return frames

    def accept_peer(self, addr):
        pass

    def send(self, frame):
        data = b"\x00" + cobs_encode(frame) + b"\x00"
        try:
            while data:
                n = os.write(self.fd, data)
                data = data[n:]
        except (BlockingIOError, OSError):
            pass  # a full or closed line: the frame is lost, as on a real wire

    def send_to(self, frame, addr):
        self.send(frame)  # one line, one peer

    def close(self):
        with contextlib.suppress(OSError):
            os.close(self.fd)


# ------------------------------------------------------------------------------------------ agent

# robot states
IDLE, LOADING, READY, WAITING, RUNNING, DONE, STOPPED, ESTOPPED, FAULT = (
    "idle", "loading", "ready", "waiting", "running", "done", "stopped", "estopped", "fault",
)  # fmt: skip


#: Hello replies whose session the host may still take up (a host resends hello until one reply
#: arrives, so several can be in flight).
OFFERS = 16


class Agent:
    """The robot side of the protocol: one loop over the link, the controller and the watchdog.

    ``clock`` is the robot's clock in seconds (monotonic); mission time runs ``speedup`` times
    faster than it (1 on a real robot; the simulator uses more to run missions quickly). The
    watchdog always uses the real monotonic clock.
    """

    def __init__(self, link, motors, pose_source, robot=None, controller=None, control_rate=20.0,
                 status_rate=10.0, watchdog=0.5, speedup=1.0, version=PROTOCOL_VERSION, log=None, key=b""):  # fmt: skip
        self.link = link
        self.motors = motors
        self.pose_source = pose_source
        self.fixed_id = robot  # --id; None: take the id the host's session says hello with
        self.robot = robot
        self.controller = controller or TrackingController()
        self.control_period = 1.0 / control_rate
        self.status_period = 1.0 / status_rate
        self.watchdog = watchdog
        self.speedup = speedup
        self.version = version
        self.log = log or (lambda message: None)
        self.key = key  # shared with the host; b"" only with --insecure
        self.state = IDLE
        self.session = None  # the session frames are accepted in
        self.offered = {}  # session -> robot id of the last OFFERS hello replies; adopted on first use
        self.last_seq = None
        self.seq = 0
        self.last_valid = None  # monotonic time of the last valid host frame
        self.traj = None  # (id, knots expected, chunks expected, sha256 announced)
        self.chunks = {}
        self.reference = None
        self.start_at = None
        self.mission_t = 0.0
        self.pose = (0.0, 0.0, 0.0)  # the last measured pose
        self.error = self.err_max = self.err_sq = 0.0
        self.err_n = 0
        self.stop_reason = ""
        self.counts = {"tag": 0, "version": 0, "stale": 0, "malformed": 0, "other_robot": 0, "other_session": 0,
                       "valid": 0}  # fmt: skip
        self.running = True

    # -- sending
    def frame(self, msg_type, obj, session, robot=None):
        self.seq += 1
        payload = obj if isinstance(obj, bytes) else json_payload(obj)
        robot = (self.robot or 0) if robot is None else robot
        return encode_frame(msg_type, robot, self.seq, payload, session, self.key, ROBOT, self.version)

    def send(self, msg_type, obj):
        self.link.send(self.frame(msg_type, obj, self.session or 0))

    def ack(self, seq, msg_type, ok=True, info=""):
        self.send(ACK, {"ack": seq, "type": msg_type, "ok": ok, "info": info})

    def reply(self, addr, msg_type, obj, session=0, robot=None):
        """Answer the sender of one frame (a hello, a frame of another version) without taking
        it as the host: a stranger replaying a hello must not divert the robot's frames."""
        frame = self.frame(msg_type, obj, session, robot)
        self.link.send_to(frame, addr) if addr is not None else self.link.send(frame)

    # -- receiving
    def handle(self, data, addr):
        """Act on one frame. Only frames that carry the key's tag are read at all; of those, a hello
        is only answered, and every other frame must belong to the current session (or adopt the
        session the last hello reply offered) with a sequence number above the last one."""
        try:
            if self.version != PROTOCOL_VERSION and data and data[0] == PROTOCOL_VERSION:
                raise VersionError(data[0])  # a test double that speaks another version
            msg_type, robot, session, seq, payload = decode_frame(data, self.key, HOST)
        except VersionError as exc:
            self.counts["version"] += 1
            self.reply(addr, ERROR, {"code": "version", "got": exc.version, "speaks": [self.version],
                                     "message": f"this agent speaks protocol version {self.version}"})  # fmt: skip
            return
        except FrameError as exc:
            self.counts["tag" if "tag" in str(exc) else "malformed"] += 1
            return
        try:
            if msg_type == HELLO:
                self.on_hello(seq, robot, parse_json_payload(payload), addr)
                return
            if session in self.offered and session != self.session:
                if robot != self.offered[session]:
                    self.counts["other_robot"] += 1
                    return
                self.adopt(session, robot)
                if addr is not None:  # the host is where its first frame of the session came from
                    self.link.accept_peer(addr)
            elif session == 0 or session != self.session:
                self.counts["other_session"] += 1  # another host, an old session, a replay
                return
            elif robot != self.robot:
                self.counts["other_robot"] += 1
                return
            if self.last_seq is not None and seq <= self.last_seq:
                self.counts["stale"] += 1  # duplicate, reordered
                return
            self.last_seq = seq
            self.last_valid = time.monotonic()
            self.counts["valid"] += 1
            if msg_type == TRAJ_CHUNK:
                self.on_chunk(seq, payload)
            else:
                self.on_message(msg_type, seq, parse_json_payload(payload))
        except FrameError:
            self.counts["malformed"] += 1

    def adopt(self, session, robot):
        """The host answered our hello reply: its session starts (and any other one ends)."""
        if self.state in (RUNNING, WAITING):
            self.halt(STOPPED, "a new host session started")
        self.session = session
        self.robot = robot
        self.offered = {}
        self.last_seq = None
        self.reset_trajectory()
        self.state = IDLE if self.state not in (ESTOPPED,) else ESTOPPED

    def on_hello(self, seq, robot, m, addr):
        """Answer with a fresh nonce of ours; the session starts when the host uses it. A hello
        changes nothing else: replayed ones (they carry a valid tag) are harmless."""
        nonce = m.get("nonce")
        if not isinstance(nonce, str) or len(nonce) != 16:
            raise FrameError("hello without a nonce")
        if self.fixed_id is not None and robot != self.fixed_id:
            self.reply(addr, ERROR, {"code": "robot_id", "nonce": nonce,
                                     "message": f"this is robot {self.fixed_id}, not {robot}"}, robot=self.fixed_id)  # fmt: skip
            return
        mine = new_nonce()
        offer = session_id(self.key, nonce, mine)
        self.offered[offer] = robot
        while len(self.offered) > OFFERS:  # the oldest go first (dicts keep insertion order)
            del self.offered[next(iter(self.offered))]
        self.counts["valid"] += 1
        reply = {"nonce": nonce, "robot_nonce": mine, "ack": seq, "robot": robot, "agent": AGENT_VERSION,
                 "protocol": self.version, "clock": time.monotonic(), "state": self.state, "speedup": self.speedup}  # fmt: skip
        self.reply(addr, HELLO_REPLY, reply, offer, robot)

    def reset_trajectory(self):
        self.traj = None
        self.chunks = {}
        self.reference = None
        self.start_at = None

    def on_chunk(self, seq, payload):
        traj_id, index, knots = unpack_chunk(payload)
        if self.traj is None or traj_id != self.traj[0] or not 0 <= index < self.traj[2]:
            self.ack(seq, TRAJ_CHUNK, False, "no such trajectory or chunk")
            return
        self.chunks[index] = knots
        self.send(ACK, {"ack": seq, "type": TRAJ_CHUNK, "ok": True, "chunk": index, "traj": traj_id})

    def on_message(self, msg_type, seq, m):
        if msg_type == HEARTBEAT:
            return
        if msg_type == TRAJ_BEGIN:
            if self.state in (RUNNING, WAITING):
                self.ack(seq, msg_type, False, "busy: stop first")
                return
            try:
                traj = (int(m["traj"]), int(m["knots"]), int(m["chunks"]), str(m["sha256"]))
            except (KeyError, TypeError, ValueError):
                raise FrameError("bad traj_begin") from None
            if self.traj is None or self.traj[0] != traj[0]:
                self.reset_trajectory()
                self.traj = traj
            self.state = LOADING
            self.ack(seq, msg_type)
        elif msg_type == TRAJ_END:
            self.on_traj_end(m)
        elif msg_type == START:
            self.on_start(seq, m)
        elif msg_type == STOP:
            if self.state in (RUNNING, WAITING):
                self.halt(STOPPED, "stop from the host")
            self.ack(seq, msg_type)
        elif msg_type == ESTOP:
            self.halt(ESTOPPED, "emergency stop from the host")
            self.reset_trajectory()
            self.ack(seq, msg_type)
        else:
            self.ack(seq, msg_type, False, "unexpected message")

    def on_traj_end(self, m):
        if self.traj is None or m.get("traj") != self.traj[0]:
            self.send(TRAJ_STATE, {"traj": m.get("traj"), "complete": False, "missing": [], "sha256": "",
                                   "info": "no such trajectory"})  # fmt: skip
            return
        traj_id, count, chunks, announced = self.traj
        missing = [i for i in range(chunks) if i not in self.chunks]
        sha = ""
        complete = False
        if not missing:
            knots = [k for i in range(chunks) for k in self.chunks[i]]
            sha = knots_sha256(knots)
            complete = len(knots) == count and sha == announced
            if complete and self.reference is None:
                try:
                    self.reference = Reference(knots)
                    self.state = READY
                except ValueError:
                    complete = False
        self.send(TRAJ_STATE, {"traj": traj_id, "complete": complete, "missing": missing[:64], "sha256": sha})

    def on_start(self, seq, m):
        if self.state == ESTOPPED or self.reference is None or m.get("traj") != self.traj[0]:
            self.ack(
                seq, START, False, "no verified trajectory" if self.state != ESTOPPED else "emergency-stopped"
            )
            return
        if self.state in (READY, STOPPED, DONE, FAULT):
            try:
                self.start_at = float(m["start_at"])
            except (KeyError, TypeError, ValueError):
                raise FrameError("bad start") from None
            x, y, h = self.reference.knots[0][1:4]
            self.pose_source.reset((x, y, math.radians(h)))
            self.pose = (x, y, math.radians(h))
            self.error = self.err_max = self.err_sq = 0.0
            self.err_n = 0
            self.mission_t = 0.0
            self.state = WAITING
        self.ack(seq, START)  # a repeated START (its ACK was lost) is acknowledged again

    # -- control
    def halt(self, state, reason):
        self.motors.stop()
        self.state = state
        self.stop_reason = reason
        self.log(f"{state}: {reason}")

    def control(self):
        now = time.monotonic()
        if self.state == WAITING and now >= self.start_at:
            self.state = RUNNING
            self.log("running")
        if self.state != RUNNING:
            return
        self.mission_t = (now - self.start_at) * self.speedup
        pose = self.pose_source.read()
        if pose is None:
            self.halt(FAULT, "no pose")
            return
        self.pose = pose
        ref = self.reference.at(self.mission_t)
        self.error = math.hypot(ref[0] - pose[0], ref[1] - pose[1])
        self.err_max = max(self.err_max, self.error)
        self.err_sq += self.error**2
        self.err_n += 1
        if self.mission_t >= self.reference.duration and self.error < 0.02:
            self.halt(DONE, "trajectory complete")
            return
        if self.mission_t >= self.reference.duration + 10.0:
            self.halt(FAULT, "did not reach the end of the trajectory")
            return
        left, right = self.controller.command(pose, ref)
        self.pose_source.wheels(left, right)
        vmax = self.controller.max_wheel_speed
        self.motors.set_motors(left / vmax, right / vmax)

    def status(self):
        pose = self.pose
        duration = self.reference.duration if self.reference else 0.0
        rms = math.sqrt(self.err_sq / self.err_n) if self.err_n else 0.0
        return {
            "state": self.state, "t": round(self.mission_t, 4), "x": round(pose[0], 5), "y": round(pose[1], 5),
            "heading": round(math.degrees(pose[2]), 3),
            "progress": round(min(1.0, self.mission_t / duration) if duration > 0 else (1.0 if self.state == DONE else 0.0), 4),
            "error": round(self.error, 5), "rms": round(rms, 5), "max": round(self.err_max, 5),
            "traj": self.traj[0] if self.traj else None, "reason": self.stop_reason, "dropped": dict(self.counts),
        }  # fmt: skip

    def check_watchdog(self):
        quiet = time.monotonic() - self.last_valid if self.last_valid is not None else 0.0
        if self.state in (RUNNING, WAITING) and quiet > self.watchdog:
            self.halt(FAULT, f"watchdog: no valid frame for {self.watchdog:.2f} s")

    def run(self, deadline=None):
        """Serve until ``self.running`` is cleared (or the monotonic ``deadline`` passes)."""
        next_control = next_status = time.monotonic()
        wall_control = self.control_period / self.speedup
        try:
            while self.running and (deadline is None or time.monotonic() < deadline):
                now = time.monotonic()
                wait = max(0.0, min(next_control, next_status) - now)
                readable, _, _ = select.select([self.link], [], [], min(wait, 0.05))
                if readable:
                    for data, addr in self.link.receive():
                        self.handle(data, addr)
                now = time.monotonic()
                self.check_watchdog()
                if now >= next_control:
                    self.control()
                    next_control = max(next_control + wall_control, now - wall_control)
                if now >= next_status:
                    if self.session is not None:
                        self.send(STATUS, self.status())
                    next_status = max(next_status + self.status_period, now - self.status_period)
        finally:
            self.motors.stop()


# ------------------------------------------------------------------------------------ command line


def _host_port(text):
    host, sep, port = text.rpartition(":")
    if not sep or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host or "0.0.0.0", int(port)


def build_parser():
    p = argparse.ArgumentParser(
        prog="robot_agent.py", description="covcli robot agent: follows trajectories sent by 'covcli track'."
    )
    link = p.add_mutually_exclusive_group(required=True)
    link.add_argument(
        "--udp", type=_host_port, metavar="HOST:PORT", help="listen for frames on this UDP address"
    )
    link.add_argument("--serial", metavar="DEVICE", help="serial device, e.g. /dev/ttyTHS1")
    p.add_argument("--baud", type=int, default=115200)
    p.add_argument("--id", type=int, default=None, help="this robot's index (default: the one the host says)")
    p.add_argument("--motors", choices=["jetbot", "none"], default="jetbot")
    p.add_argument(
        "--mocap-udp",
        type=_host_port,
        metavar="HOST:PORT",
        help="receive poses from motion capture here (default: odometry)",
    )
    p.add_argument("--wheel-base", type=float, default=0.12, help="distance between the wheels, m")
    p.add_argument("--max-wheel-speed", type=float, default=0.3, help="wheel speed at motor value 1.0, m/s")
    p.add_argument(
        "--watchdog", type=float, default=0.5, help="stop when no valid frame came for this long, s"
    )
    p.add_argument("--control-rate", type=float, default=20.0, help="controller rate, Hz (mission time)")
    p.add_argument(
        "--speedup",
        type=float,
        default=1.0,
        help="mission seconds per real second (dry runs with --motors none only)",
    )
    p.add_argument("--key-file", metavar="FILE", help="the key shared with the host (at least 16 bytes)")
    p.add_argument(
        "--insecure", action="store_true", help="run without a key: any host on the link can drive this robot"
    )
    p.add_argument("--quiet", action="store_true")
    return p  # fmt: skip


def make_link(args):
    if args.udp:
        return UdpLink(*args.udp)
    return SerialLink(args.serial, args.baud)


def main(argv=None):
    args = build_parser().parse_args(argv)
    if args.speedup != 1.0 and args.motors != "none":
        sys.exit("robot_agent.py: error: --speedup is for dry runs (--motors none)")
    for name in ("wheel_base", "max_wheel_speed", "watchdog", "control_rate", "speedup"):
        if not getattr(args, name) > 0:
            sys.exit("robot_agent.py: error: --{} must be positive".format(name.replace("_", "-")))
    log = (lambda message: None) if args.quiet else (lambda message: print("robot_agent: " + message, file=sys.stderr, flush=True))  # fmt: skip
    if (args.key_file is None) == (not args.insecure):
        sys.exit("robot_agent.py: error: give --key-file FILE (the key shared with the host) or --insecure")
    try:
        key = read_key_file(args.key_file) if args.key_file else b""
    except (OSError, ValueError) as exc:
        sys.exit(f"robot_agent.py: error: {exc}")
    try:
        link = make_link(args)
        motors = JetBotMotors() if args.motors == "jetbot" else NoMotors()
        if args.mocap_udp:
            pose = MocapPose(args.mocap_udp, args.id if args.id is not None else 0)
        else:
            pose = OdometryPose(args.wheel_base, lambda: time.monotonic() * args.speedup)
    except (OSError, ValueError, ImportError) as exc:
        sys.exit(f"robot_agent.py: error: {exc}")
    controller = TrackingController(wheel_base=args.wheel_base, max_wheel_speed=args.max_wheel_speed)
    agent = Agent(link, motors, pose, robot=args.id, controller=controller, control_rate=args.control_rate,
                  watchdog=args.watchdog, speedup=args.speedup, log=log, key=key)  # fmt: skip
    log(f"listening on {link.address} (protocol {PROTOCOL_VERSION})")
    try:
        agent.run()
    except KeyboardInterrupt:
        pass
    finally:
        link.close()


if __name__ == "__main__":
    main()
