"""The covcli robot protocol, host side (docs/protocol.md describes it in full).

The frame codec lives in ``robot_agent.py``, the one file that is copied to robots, so that
robot and host can never disagree on it; this module re-exports it and adds what only the host
needs: turning a trajectory's setpoints into the knots that are uploaded.
"""

from __future__ import annotations

import numpy as np

from covcli.track.robot_agent import (  # noqa: F401  (the public codec)
    ACK,
    CHUNK_HEADER,
    ERROR,
    ESTOP,
    HEADER,
    HEARTBEAT,
    HELLO,
    HELLO_REPLY,
    HOST,
    KNOT,
    KNOTS_PER_CHUNK,
    MAX_PAYLOAD,
    MESSAGE_NAMES,
    PROTOCOL_VERSION,
    ROBOT,
    START,
    STATUS,
    STOP,
    TAG_SIZE,
    TRAJ_BEGIN,
    TRAJ_CHUNK,
    TRAJ_END,
    TRAJ_STATE,
    FrameError,
    Reference,
    StreamDeframer,
    VersionError,
    cobs_decode,
    cobs_encode,
    decode_frame,
    encode_frame,
    json_payload,
    knots_sha256,
    new_nonce,
    pack_chunk,
    parse_json_payload,
    read_key_file,
    session_id,
    unpack_chunk,
)

#: Knots reproduce every setpoint within these bounds (the artefact keeps micrometres and
#: 1e-4 degrees; the upload keeps 10 micrometres and 0.001 degrees).
POSITION_TOLERANCE = 1e-5
HEADING_TOLERANCE = 1e-3


def setpoint_knots(t, x, y, heading_deg) -> list[tuple[float, float, float, float]]:
    """The fewest setpoints that linear interpolation in time turns back into all of them.

    A trajectory is straight lines and turns at constant rates sampled every dt, so most
    setpoints lie on the line between their neighbours; dropping them shrinks an upload about a
    hundredfold (which matters at 115200 baud). Headings are unwrapped first, so interpolation
    between two knots turns the short way. Split recursively at the worst setpoint
    (Douglas-Peucker in time) until every dropped one is within the tolerances.
    """
    t = np.asarray(t, float)
    pts = np.column_stack([np.asarray(x, float), np.asarray(y, float)])
    h = np.degrees(np.unwrap(np.radians(np.asarray(heading_deg, float))))
    n = len(t)
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        span = t[b] - t[a]
        f = (t[a + 1 : b] - t[a]) / span if span > 0 else np.zeros(b - a - 1)
        p = pts[a] + f[:, None] * (pts[b] - pts[a])
        q = h[a] + f * (h[b] - h[a])
        dp = np.hypot(*(p - pts[a + 1 : b]).T) / POSITION_TOLERANCE
        dq = np.abs(q - h[a + 1 : b]) / HEADING_TOLERANCE
        worst = np.maximum(dp, dq)
        i = int(np.argmax(worst))
        if worst[i] > 1.0:
            m = a + 1 + i
            keep[m] = True
            stack.append((a, m))
            stack.append((m, b))
    idx = np.flatnonzero(keep)
    return [(float(t[i]), float(pts[i, 0]), float(pts[i, 1]), float(h[i])) for i in idx]


def chunks_of(knots: list, size: int = KNOTS_PER_CHUNK) -> list[list]:
    return [knots[i : i + size] for i in range(0, len(knots), size)] or [[]]
