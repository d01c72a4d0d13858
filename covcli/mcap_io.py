"""MCAP files that open in Foxglove: the map, the regions, the paths and the robots over time.

Messages are JSON with JSON-Schema schemas named after Foxglove's well-known types (the field
layouts of foxglove.Grid, foxglove.SceneUpdate, foxglove.FrameTransform and foxglove.PoseInFrame,
written out here as schemas so that every message can be validated). Topics:

- ``/map`` (foxglove.Grid): cells to cover in white, the rest in dark grey (fields red, green,
  blue, alpha and ``cover`` = 1 or 0);
- ``/regions`` (foxglove.Grid): one colour per robot (fields red, green, blue, alpha and ``robot``,
  -1 outside every region);
- ``/paths`` (foxglove.SceneUpdate): one entity per robot with its path as a line strip;
- ``/tf`` (foxglove.FrameTransform): ``map`` -> ``robot_<i>``;
- ``/robot_<i>/pose`` (foxglove.PoseInFrame): the reference pose of robot i.

Poses and transforms come at every knot of the trajectory (where the motion changes) and, in
between, ``rate`` times per second of mission time (:data:`DEFAULT_RATE`), so Foxglove shows the
same motion as the trajectory while the file grows with mission time at a chosen rate, not with
``1 / dt``. A mission so long that this would exceed :data:`MAX_RATE_POSES` poses is written at a
lower rate (the ``covcli`` metadata record says which).

The file is written whole by :mod:`covcli.mcap_file` (its pose and transform messages as
fixed-width JSON rows, see :func:`_pose_rows`); the live log of ``covcli track`` goes through
mcap's own Writer (:class:`McapStream`).

Times are simulated, from 0 at the start of the mission, so files are reproducible. The file also
holds a ``covcli`` metadata record (version, inputs, parameters) and the JSON artefacts it was
made from as attachments. The MCAP writer needs a seekable file: it cannot write to a pipe.
"""

from __future__ import annotations

import base64
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from covcli import CovcliError, __version__
from covcli._arrays import unique
from covcli.artefacts import Envelope, PlanV1, check_writable, current_umask, to_text

#: Poses per second of mission time between knots.
DEFAULT_RATE = 20.0
#: Poses formatted and written at a time by write_mcap (bounds its memory: about 70 MB a slice).
POSES_PER_SLICE = 50_000
#: Most poses written between knots over all robots (about 30 bytes each after compression);
#: beyond it the rate is lowered.
MAX_RATE_POSES = 200_000

ROBOT_RGB = [(214, 39, 40), (44, 160, 44), (148, 103, 189), (255, 127, 14), (23, 190, 207), (227, 119, 194),
             (140, 86, 75), (188, 189, 34), (127, 127, 127), (31, 119, 180)]  # fmt: skip

# ------------------------------------------------------------------------------ schemas

_TIME = {"type": "object", "properties": {"sec": {"type": "integer", "minimum": 0},
         "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}, "required": ["sec", "nsec"]}  # fmt: skip
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}, "required": list("xyz")}
_VEC2 = {"type": "object", "properties": {k: {"type": "number"} for k in "xy"}, "required": list("xy")}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}, "required": list("xyzw")}
_POSE = {
    "type": "object",
    "properties": {"position": _VEC3, "orientation": _QUAT},
    "required": ["position", "orientation"],
}
_COLOR = {"type": "object", "properties": {k: {"type": "number", "minimum": 0, "maximum": 1} for k in "rgba"},
          "required": list("rgba")}  # fmt: skip


def _obj(props: dict) -> dict:
    return {"type": "object", "properties": props, "required": list(props)}


GRID_SCHEMA = {
    "title": "foxglove.Grid",
    **_obj({
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": _POSE,
        "column_count": {"type": "integer", "minimum": 0},
        "cell_size": _VEC2,
        "row_stride": {"type": "integer", "minimum": 0},
        "cell_stride": {"type": "integer", "minimum": 0},
        "fields": {"type": "array", "items": _obj({
            "name": {"type": "string"}, "offset": {"type": "integer", "minimum": 0},
            "type": {"type": "integer", "minimum": 0, "maximum": 8}})},
        "data": {"type": "string", "contentEncoding": "base64"},
    }),
}  # fmt: skip
_LINE = _obj({
    "type": {"type": "integer", "minimum": 0, "maximum": 2},
    "pose": _POSE,
    "thickness": {"type": "number", "minimum": 0},
    "scale_invariant": {"type": "boolean"},
    "points": {"type": "array", "items": _VEC3},
    "color": _COLOR,
    "colors": {"type": "array", "items": _COLOR},
    "indices": {"type": "array", "items": {"type": "integer", "minimum": 0}},
})  # fmt: skip
_ENTITY = _obj({
    "timestamp": _TIME,
    "frame_id": {"type": "string"},
    "id": {"type": "string"},
    "lifetime": _TIME,
    "frame_locked": {"type": "boolean"},
    "metadata": {"type": "array", "items": _obj({"key": {"type": "string"}, "value": {"type": "string"}})},
    **{name: {"type": "array"} for name in ("arrows", "cubes", "spheres", "cylinders", "triangles", "texts", "models")},
    "lines": {"type": "array", "items": _LINE},
})  # fmt: skip
SCENE_UPDATE_SCHEMA = {
    "title": "foxglove.SceneUpdate",
    **_obj({
        "deletions": {"type": "array", "items": _obj({
            "timestamp": _TIME, "type": {"type": "integer", "minimum": 0, "maximum": 1}, "id": {"type": "string"}})},
        "entities": {"type": "array", "items": _ENTITY},
    }),
}  # fmt: skip
FRAME_TRANSFORM_SCHEMA = {
    "title": "foxglove.FrameTransform",
    **_obj({"timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
            "translation": _VEC3, "rotation": _QUAT}),
}  # fmt: skip
POSE_IN_FRAME_SCHEMA = {
    "title": "foxglove.PoseInFrame",
    **_obj({"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}),
}
SCHEMAS = {
    "foxglove.Grid": GRID_SCHEMA,
    "foxglove.SceneUpdate": SCENE_UPDATE_SCHEMA,
    "foxglove.FrameTransform": FRAME_TRANSFORM_SCHEMA,
    "foxglove.PoseInFrame": POSE_IN_FRAME_SCHEMA,
}

# ------------------------------------------------------------------------------ messages


def _time(seconds: float) -> dict:
    ns = int(round(seconds * 1e9))
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _quat(heading_deg: float) -> dict:
    h = math.radians(heading_deg) / 2.0
    return {"x": 0.0, "y": 0.0, "z": math.sin(h), "w": math.cos(h)}


def grid_message(plan: PlanV1, rgba: np.ndarray, extra_name: str, extra: np.ndarray) -> dict:
    """A foxglove.Grid of the plan's cells: 4 uint8 colour bytes and one int8 value per cell,
    row 0 at ymin (the grid pose is its lower-left corner)."""
    g = plan.grid
    cells = np.concatenate([rgba.astype(np.uint8), extra.astype(np.int8).view(np.uint8)[..., None]], axis=-1)
    return {
        "timestamp": _time(0.0),
        "frame_id": "map",
        "pose": {"position": {"x": g.xmin, "y": g.ymin, "z": 0.0}, "orientation": _quat(0.0)},
        "column_count": g.nx,
        "cell_size": {"x": g.cell_size, "y": g.cell_size},
        "row_stride": 5 * g.nx,
        "cell_stride": 5,
        "fields": [
            {"name": "red", "offset": 0, "type": 1},
            {"name": "green", "offset": 1, "type": 1},
            {"name": "blue", "offset": 2, "type": 1},
            {"name": "alpha", "offset": 3, "type": 1},
            {"name": extra_name, "offset": 4, "type": 2},
        ],
        "data": base64.b64encode(np.ascontiguousarray(cells).tobytes()).decode("ascii"),
    }


def paths_message(plan: PlanV1) -> dict:
    g = plan.grid
    step = g.cell_size / plan.subdivision
    return lines_message({
        r.index: ([(g.xmin + (ix + 0.5) * step, g.ymin + (iy + 0.5) * step) for ix, iy in r.waypoints],
                  {"heuristic": r.heuristic})
        for r in plan.robots
    }, thickness=max(0.01, step / 10))  # fmt: skip


def lines_message(paths: dict[int, tuple[list, dict]], thickness: float) -> dict:
    """A foxglove.SceneUpdate with one line strip per robot: ``{robot: ([(x, y), ...], metadata)}``."""
    entities = []
    for index, (xy, meta) in paths.items():
        red, green, blue = ROBOT_RGB[index % len(ROBOT_RGB)]
        points = [{"x": float(x), "y": float(y), "z": 0.01} for x, y in xy]
        entities.append({
            "timestamp": _time(0.0), "frame_id": "map", "id": f"path_{index}", "lifetime": _time(0.0),
            "frame_locked": False, "metadata": [{"key": "robot", "value": str(index)}]
            + [{"key": k, "value": str(v)} for k, v in meta.items()],
            "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "triangles": [], "texts": [], "models": [],
            "lines": [{
                "type": 0, "pose": {"position": {"x": 0.0, "y": 0.0, "z": 0.0}, "orientation": _quat(0.0)},
                "thickness": thickness, "scale_invariant": False, "points": points,
                "color": {"r": red / 255, "g": green / 255, "b": blue / 255, "a": 1.0}, "colors": [], "indices": [],
            }],
        })  # fmt: skip
    return {"deletions": [], "entities": entities}


def _dumps(message: dict) -> bytes:
    return json.dumps(message, separators=(",", ":"), sort_keys=True).encode("utf-8")


def _pose_rows(ns: np.ndarray, robot: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The /tf and /robot_i/pose messages of many poses at once, as rows of bytes of one width:
    the JSON of transform_message and pose_message (keys sorted, as ``_dumps`` writes them) with
    numbers to nine decimals (fewer past 1,000 km), right-aligned among blanks (tests check that
    they read back as those messages). One width is what lets covcli.mcap_file write them as
    numpy records."""
    from covcli.mcap_file import fixed_numbers, pad_rows, text_rows

    n = len(ns)
    half = np.radians(poses[:, 2] % 360.0) / 2.0
    w, z = fixed_numbers(np.cos(half), 9), fixed_numbers(np.sin(half), 9)
    # nine decimals (a nanometre) while that keeps within a double's 15 significant digits
    biggest = float(np.abs(poses[:, :2]).max()) if n else 0.0
    places = int(np.clip(15 - len(str(int(biggest))), 0, 9))
    x, y = fixed_numbers(poses[:, 0], places), fixed_numbers(poses[:, 1], places)
    sec, nsec = fixed_numbers(ns // 1_000_000_000, 0), fixed_numbers(ns % 1_000_000_000, 0)
    names = {int(i): f'"robot_{int(i)}"'.encode() for i in unique(robot)}
    name_width = max(len(v) for v in names.values())
    table = np.full((max(names) + 1, name_width), ord(" "), dtype=np.uint8)
    for i, v in names.items():
        table[i, : len(v)] = np.frombuffer(v, dtype=np.uint8)
    child = table[robot]
    rotation = [b'{"w":', w, b',"x":0.0,"y":0.0,"z":', z, b"}"]
    position = [b'{"x":', x, b',"y":', y, b',"z":0.0}']
    stamp = [b'{"nsec":', nsec, b',"sec":', sec, b"}"]
    tf = text_rows([b'{"child_frame_id":', child, b',"parent_frame_id":"map","rotation":', *rotation,
                    b',"timestamp":', *stamp, b',"translation":', *position, b"}"], n)  # fmt: skip
    pose = text_rows([b'{"frame_id":"map","pose":{"orientation":', *rotation, b',"position":', *position,
                      b'},"timestamp":', *stamp, b"}"], n)  # fmt: skip
    width = max(tf.shape[1], pose.shape[1])
    return pad_rows(tf, width), pad_rows(pose, width)


def pose_message(seconds: float, x: float, y: float, heading_deg: float) -> dict:
    """A foxglove.PoseInFrame in the map frame."""
    return {"timestamp": _time(seconds), "frame_id": "map",
            "pose": {"position": {"x": x, "y": y, "z": 0.0}, "orientation": _quat(heading_deg)}}  # fmt: skip


def transform_message(seconds: float, child: str, x: float, y: float, heading_deg: float) -> dict:
    """A foxglove.FrameTransform map -> child."""
    return {"timestamp": _time(seconds), "parent_frame_id": "map", "child_frame_id": child,
            "translation": {"x": x, "y": y, "z": 0.0}, "rotation": _quat(heading_deg)}  # fmt: skip


class McapStream:
    """An MCAP file written while something runs (the log of ``covcli track``).

    Messages go to ``<target>.partial`` beside the target, and at least every
    :data:`FLUSH_SECONDS` the chunk in progress is finished and handed to the operating system,
    so a process killed outright (SIGKILL, power cut of the host aside) leaves a ``.partial``
    file holding everything up to the last flush: an MCAP without its summary, which
    :func:`read_summary` (and ``covcli inspect``) reads record by record. :meth:`close` finishes
    the file (summary, index) and renames it to the target, so a complete log never sits under
    the target name half-written. Schemas: the Foxglove ones of this module, plus any given to
    :meth:`channel`.
    """

    #: Longest stretch of recorded messages a crash may lose.
    FLUSH_SECONDS = 0.5

    def __init__(self, path: str | Path):
        import time

        from mcap.writer import CompressionType, Writer

        if str(path) == "-":
            raise CovcliError("an MCAP file needs a real, seekable file: give a file name, not '-'")
        self.target = Path(path)
        check_writable(self.target)
        self.tmp = str(self.target) + ".partial"
        try:
            if os.path.lexists(self.tmp):  # a stale log of a killed run: replaced, never followed
                if os.path.islink(self.tmp) or not os.path.isfile(self.tmp):
                    raise CovcliError(f"{self.tmp} exists and is not a log file: move it away first")
                os.unlink(self.tmp)
            flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_NOFOLLOW", 0)
            self.stream = os.fdopen(os.open(self.tmp, flags, 0o666), "wb")
        except OSError as exc:
            raise CovcliError(f"cannot write {self.tmp}: {exc.strerror or exc}") from None
        self._clock = time.monotonic
        self._flushed = self._clock()
        self.writer = Writer(self.stream, compression=CompressionType.ZSTD)
        self.writer.start(profile="", library=f"covcli {__version__}")
        self.schema_ids: dict[str, int] = {}
        self.sequence = 0
        self.closed = False

    def channel(self, topic: str, schema_name: str, schema: dict | None = None, **meta) -> int:
        if schema_name not in self.schema_ids:
            data = schema if schema is not None else SCHEMAS[schema_name]
            self.schema_ids[schema_name] = self.writer.register_schema(
                name=schema_name, encoding="jsonschema", data=_dumps(data)
            )
        return self.writer.register_channel(topic=topic, message_encoding="json", schema_id=self.schema_ids[schema_name],
                                            metadata={k: str(v) for k, v in meta.items()})  # fmt: skip

    def write(self, channel: int, seconds: float, message: dict) -> None:
        ns = max(0, int(round(seconds * 1e9)))
        self.sequence += 1
        self.writer.add_message(
            channel, log_time=ns, publish_time=ns, sequence=self.sequence, data=_dumps(message)
        )
        if self._clock() - self._flushed >= self.FLUSH_SECONDS:
            self.flush()

    def flush(self) -> None:
        """Finish the chunk in progress and pass every byte so far to the operating system."""
        self.writer.flush()
        self._flushed = self._clock()

    def metadata(self, name: str, values: dict[str, str]) -> None:
        self.writer.add_metadata(name, values)

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self.writer.finish()
            self.stream.close()
            os.replace(self.tmp, self.target)
        except OSError as exc:  # the .partial file stays: it holds what was recorded
            raise CovcliError(
                f"cannot finish the log {self.target}: {exc.strerror or exc} (see {self.tmp})"
            ) from None


def check_rate(rate: float) -> None:
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate > 0):
        raise CovcliError(f"rate must be a positive number of poses per second, got {rate!r}")


def effective_rate(traj, rate: float = DEFAULT_RATE) -> float:
    """``rate``, lowered where the mission is so long that it would give more than
    :data:`MAX_RATE_POSES` poses between knots."""
    check_rate(rate)
    seconds = sum(r.mission_time for r in traj.robots)
    return min(float(rate), MAX_RATE_POSES / seconds) if seconds > 0 else float(rate)


def pose_times(knots: np.ndarray, rate: float) -> np.ndarray:
    """Times (s) of a robot's poses in the file: every knot, and ``rate`` per second in between."""
    end = float(knots[-1, 0])
    grid = np.arange(int(math.floor(end * rate + 1e-9)) + 1) / rate
    return unique(np.concatenate([knots[:, 0], grid[grid <= end]]))


def pose_arrays(traj, rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every pose of a mission file (MCAP or rosbag2): times (ns), robot indices and poses (x, y,
    heading in degrees, unwrapped) at each robot's :func:`pose_times`, in time order across robots
    (the robot index breaks ties)."""
    from covcli.trajectory import sample

    times, robot, poses = [], [], []
    for r, k in zip(traj.robots, traj.robot_knots()):
        when = pose_times(k, rate)
        times.append(np.round(when * 1e9).astype(np.int64))
        robot.append(np.full(len(when), r.index))
        poses.append(sample(k, when))
    times, robot, poses = np.concatenate(times), np.concatenate(robot), np.concatenate(poses)
    order = np.lexsort((robot, times))
    return times[order], robot[order], poses[order]


def pose_events(traj, rate: float) -> list[tuple[int, int, float, float, float]]:
    """:func:`pose_arrays` as (ns, robot, x, y, heading) tuples."""
    times, robot, poses = pose_arrays(traj, rate)
    return list(zip(times.tolist(), robot.tolist(), *(poses[:, c].tolist() for c in range(3))))


def write_mcap(
    path: str | Path, plan: PlanV1, traj, sources: dict[str, Envelope], rate: float = DEFAULT_RATE
) -> None:
    """Write the MCAP file (atomically: a temporary file in the same folder, then renamed).

    ``traj`` is a trajectory of either version (setpoints are knots too); poses come at its knots
    and ``rate`` per second between them (see the module docstring)."""
    from covcli.mcap_file import McapFile

    rate = effective_rate(traj, rate)
    if str(path) == "-":
        raise CovcliError("an MCAP file needs a real, seekable file: give --mcap a file name, not '-'")
    target = Path(path)
    parent = check_writable(target)
    a = np.array(plan.assignment)
    map_rgba = np.where((a >= 0)[..., None], np.array([255, 255, 255, 255]), np.array([60, 60, 60, 255]))
    region_rgba = np.zeros(a.shape + (4,), dtype=np.uint8)
    for i in range(len(plan.robots)):
        region_rgba[a == i] = (*ROBOT_RGB[i % len(ROBOT_RGB)], 160)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=parent)
    try:
        with os.fdopen(fd, "wb") as stream:
            out = McapFile(stream, profile="", library=f"covcli {__version__}")
            schema_ids = {
                name: out.schema(name, "jsonschema", _dumps(schema)) for name, schema in SCHEMAS.items()
            }

            def channel(topic, schema, **meta):
                return out.channel(topic, "json", schema_ids[schema], {k: str(v) for k, v in meta.items()})

            ch_map = channel("/map", "foxglove.Grid")
            ch_regions = channel("/regions", "foxglove.Grid")
            ch_paths = channel("/paths", "foxglove.SceneUpdate")
            ch_tf = channel("/tf", "foxglove.FrameTransform")
            ch_pose = {
                r.index: channel(f"/robot_{r.index}/pose", "foxglove.PoseInFrame", robot=r.index)
                for r in traj.robots
            }
            for ch, message in (
                (ch_map, grid_message(plan, map_rgba, "cover", (a >= 0).astype(int))),
                (ch_regions, grid_message(plan, region_rgba, "robot", a)),
                (ch_paths, paths_message(plan)),
            ):
                out.message(ch, 0, _dumps(message))
            # robots over time, in time order across robots: per pose its /tf message, then its pose
            ns, robot, poses = pose_arrays(traj, rate)
            pose_channel = np.zeros(max(ch_pose) + 1, dtype=np.uint16)
            for index, ch in ch_pose.items():
                pose_channel[index] = ch
            # in slices, so that the rows in memory stay bounded (about 1.4 kB a pose while built)
            for start in range(0, len(ns), POSES_PER_SLICE):
                part = slice(start, start + POSES_PER_SLICE)
                n = len(ns[part])
                tf, pose = _pose_rows(ns[part], robot[part], poses[part])
                out.messages(
                    channels=np.stack(
                        [np.full(n, ch_tf, dtype=np.uint16), pose_channel[robot[part]]], axis=1
                    ).ravel(),
                    log_times=np.repeat(ns[part], 2),
                    sequences=np.repeat(np.arange(start, start + n), 2),
                    data=np.stack([tf, pose], axis=1).reshape(2 * n, tf.shape[1]),
                )
            out.metadata("covcli", {
                "version": __version__,
                "rate_hz": repr(rate),
                "inputs": json.dumps(traj.inputs, sort_keys=True),
                "params": json.dumps(traj.params, sort_keys=True),
                "plan_inputs": json.dumps(plan.inputs, sort_keys=True),
            })  # fmt: skip
            for name, artefact in sources.items():
                text = artefact if isinstance(artefact, bytes) else to_text(artefact).encode("utf-8")
                out.attachment(name, "application/json", text)
            out.finish()
        os.chmod(tmp, 0o666 & ~current_umask())
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def read_summary(path: str | Path) -> dict:
    """What an MCAP file holds: topics with schema and message counts, metadata, attachments.

    A file without its summary (the ``.partial`` log of a killed ``covcli track``) is read
    record by record up to where it ends; the result then says ``"complete": false``."""
    import stat

    from mcap.reader import make_reader

    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise CovcliError(f"{path} is not a regular file: give an MCAP file on disk")
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such file") from None
    except OSError as exc:
        raise CovcliError(f"cannot read {path}: {exc.strerror or exc}") from None
    try:
        with open(path, "rb") as f:
            f.seek(-8, os.SEEK_END)
            complete = f.read(8) == b"\x89MCAP0\r\n"
    except OSError:
        complete = True  # let the reader below say what is wrong
    if not complete:
        return _read_partial(path)
    try:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            stats = summary.statistics
            topics = {
                ch.topic: {
                    "schema": summary.schemas[ch.schema_id].name,
                    "messages": stats.channel_message_counts.get(cid, 0),
                }
                for cid, ch in sorted(summary.channels.items())
            }
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = [a.name for a in reader.iter_attachments()]
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such file") from None
    except Exception as exc:  # the mcap reader raises many kinds for a damaged file
        raise CovcliError(f"{path} is not a readable MCAP file ({type(exc).__name__}: {exc})") from None
    return {"topics": topics, "metadata": metadata, "attachments": attachments, "complete": True,
            "messages": stats.message_count, "duration_s": (stats.message_end_time - stats.message_start_time) / 1e9}  # fmt: skip


def _read_partial(path: str | Path) -> dict:
    """:func:`read_summary` of an MCAP file cut short: every whole record up to the cut."""
    from mcap.records import Attachment, Channel, Message, Metadata, Schema
    from mcap.stream_reader import StreamReader

    schemas, channels, counts, metadata, attachments = {}, {}, {}, {}, []
    first = last = None
    try:
        with open(path, "rb") as f:
            try:
                for record in StreamReader(f, skip_magic=False, emit_chunks=False).records:
                    if isinstance(record, Schema):
                        schemas[record.id] = record.name
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                        first = record.log_time if first is None else min(first, record.log_time)
                        last = record.log_time if last is None else max(last, record.log_time)
                    elif isinstance(record, Metadata):
                        metadata[record.name] = dict(record.metadata)
                    elif isinstance(record, Attachment):
                        attachments.append(record.name)
            except Exception:  # noqa: BLE001, S110 - the cut: a record or chunk that was not finished
                pass
    except FileNotFoundError:
        raise CovcliError(f"{path}: no such file") from None
    except OSError as exc:
        raise CovcliError(f"cannot read {path}: {exc.strerror or exc}") from None
    if not channels and not schemas:
        raise CovcliError(f"{path} is not a readable MCAP file (no records before it ends)")
    topics = {ch.topic: {"schema": schemas.get(ch.schema_id, "?"), "messages": counts.get(cid, 0)}
              for cid, ch in sorted(channels.items())}  # fmt: skip
    return {"topics": topics, "metadata": metadata, "attachments": attachments, "complete": False,
            "messages": sum(counts.values()), "duration_s": 0.0 if first is None else (last - first) / 1e9}  # fmt: skip


def foxglove_layout(traj) -> dict:
    """A Foxglove layout (``Layouts > Import from file``) for covcli's MCAP file: a 3D panel in the
    ``map`` frame, seen from above over the whole map, with the map and regions grids coloured from
    their RGBA fields, the paths and every robot's pose on; beside it a plot of each robot's x and y
    over mission time."""
    x0, y0, x1, y1 = traj.map.bounds
    span = max(x1 - x0, y1 - y0)
    topics = {
        "/map": {"visible": True, "colorMode": "rgba-fields", "frameLocked": True},
        "/regions": {"visible": True, "colorMode": "rgba-fields", "frameLocked": True},
        "/paths": {"visible": True},
    }
    for r in traj.robots:
        rgb = ROBOT_RGB[r.index % len(ROBOT_RGB)]
        topics[f"/robot_{r.index}/pose"] = {
            "visible": True, "type": "arrow", "color": "#{:02x}{:02x}{:02x}ff".format(*rgb),
        }  # fmt: skip
    three_d = {
        "cameraState": {
            "perspective": False, "distance": 1.6 * span, "phi": 0.0, "thetaOffset": 90.0,
            "targetOffset": [(x0 + x1) / 2, (y0 + y1) / 2, 0.0], "target": [0.0, 0.0, 0.0],
            "targetOrientation": [0.0, 0.0, 0.0, 1.0], "fovy": 45.0, "near": 0.01, "far": 10 * span + 100,
        },
        "followTf": "map",
        "followMode": "follow-none",
        "scene": {},
        "transforms": {},
        "topics": topics,
        "layers": {},
        "publish": {"type": "point"},
        "imageMode": {},
    }  # fmt: skip
    plot = {
        "paths": [
            {
                "value": f"/robot_{r.index}/pose.pose.position.{axis}",
                "enabled": True,
                "timestampMethod": "receiveTime",
            }
            for r in traj.robots
            for axis in "xy"
        ],
        "showLegend": True,
        "xAxisVal": "timestamp",
    }
    return {
        "configById": {"3D!covcli": three_d, "Plot!covcli": plot},
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1.0},
        "layout": {"first": "3D!covcli", "second": "Plot!covcli", "direction": "row", "splitPercentage": 72},
    }
