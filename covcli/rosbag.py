"""A rosbag2 of a mission, for ROS 2 users (``covcli export --format rosbag2``).

A folder that ``ros2 bag info`` / ``ros2 bag play`` read: MCAP storage, CDR messages with
``ros2msg`` schemas, and the ``metadata.yaml`` beside them. The serialiser is ``rosbags`` (a
maintained pure-Python library for rosbag files), not hand-written CDR. Topics, all in frame
``map``, times from 0 at the start of the mission (as in covcli's own MCAP):

- ``/map`` (nav_msgs/msg/OccupancyGrid): 0 for cells to cover, 100 for the rest;
- ``/regions`` (nav_msgs/msg/OccupancyGrid): robot i's cells as ``region_value(i, n)`` (spread over
  1..100 so that RViz's colour schemes tell them apart), -1 outside every region;
- ``/robot_<i>/plan`` (nav_msgs/msg/Path): the planned poses (the trajectory's knots), each stamped
  with its planned time;
- ``/tf`` (tf2_msgs/msg/TFMessage) ``map`` -> ``robot_<i>`` and ``/robot_<i>/pose``
  (geometry_msgs/msg/PoseStamped): the reference pose at every knot and ``rate`` per second between
  (as :func:`covcli.mcap_io.pose_times`).

The grids and paths are published once, at time 0, with transient-local QoS (as map_server
latches ``/map``), so a player's late subscriber still gets them.
"""

from __future__ import annotations

import math
import shutil
from pathlib import Path

import numpy as np

from covcli import CovcliError

#: The message definitions used (ROS 2 Humble's; these four types are the same in every release).
STORE = "ros2_humble"
TOPIC_TYPES = {
    "/map": "nav_msgs/msg/OccupancyGrid",
    "/regions": "nav_msgs/msg/OccupancyGrid",
    "/tf": "tf2_msgs/msg/TFMessage",
}


def region_value(robot: int, robots: int) -> int:
    """The /regions value of robot ``robot``'s cells in a team of ``robots``."""
    return int(round(1 + 99 * robot / max(robots - 1, 1)))


def _latched_qos():
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    forever = QosTime(sec=2147483647, nsec=4294967295)
    return Qos(history=QosHistory.KEEP_LAST, depth=1, reliability=QosReliability.RELIABLE,
               durability=QosDurability.TRANSIENT_LOCAL, deadline=forever, lifespan=forever,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=forever,
               avoid_ros_namespace_conventions=False)  # fmt: skip


def write_rosbag2(folder: str | Path, plan, traj, rate: float | None = None) -> dict[str, int]:
    """Write the mission as a rosbag2 folder (replaced only once complete); topic -> messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    from covcli.mcap_io import DEFAULT_RATE, effective_rate, pose_times
    from covcli.trajectory import sample

    folder = Path(folder)
    if str(folder) == "-":
        raise CovcliError("a rosbag2 is a folder: give a folder name, not '-'")
    if folder.exists() and not (folder.is_dir() and (folder / "metadata.yaml").is_file()):
        raise CovcliError(f"{folder} exists and is not a rosbag2 folder: give a new folder name")
    parent = folder.parent if str(folder.parent) else Path(".")
    if not parent.is_dir():
        raise CovcliError(f"cannot write {folder}: folder {parent} does not exist")
    if len(traj.robots) != len(plan.robots) or traj.inputs.get("plan") not in (None, _plan_hash(plan)):
        raise CovcliError("the trajectory was not made from this plan (its 'inputs.plan' hash differs)")
    rate = effective_rate(traj, DEFAULT_RATE if rate is None else rate)
    ts = get_typestore(Stores(STORE))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quaternion, Pose = (
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
        T["geometry_msgs/msg/Pose"],
    )
    Vector3, Transform = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Transform"]
    PoseStamped, TransformStamped = (
        T["geometry_msgs/msg/PoseStamped"],
        T["geometry_msgs/msg/TransformStamped"],
    )
    OccupancyGrid, MapMetaData = T["nav_msgs/msg/OccupancyGrid"], T["nav_msgs/msg/MapMetaData"]
    PathMsg, TFMessage = T["nav_msgs/msg/Path"], T["tf2_msgs/msg/TFMessage"]

    def stamp(ns: int):
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def quat(heading_deg: float):
        h = math.radians(heading_deg) / 2
        return Quaternion(x=0.0, y=0.0, z=math.sin(h), w=math.cos(h))

    g = plan.grid
    a = np.array(plan.assignment)
    n = len(plan.robots)
    info = MapMetaData(map_load_time=stamp(0), resolution=float(g.cell_size), width=g.nx, height=g.ny,
                       origin=Pose(position=Point(x=float(g.xmin), y=float(g.ymin), z=0.0), orientation=quat(0.0)))  # fmt: skip
    regions = np.full(a.shape, -1, dtype=np.int8)
    for i in range(n):
        regions[a == i] = region_value(i, n)
    grids = {
        "/map": np.where(a >= 0, 0, 100).astype(np.int8),
        "/regions": regions,
    }
    # written under a hidden folder beside the target, with the target's name (the storage file
    # inside is named after its folder), and moved into place once complete
    scratch = folder.with_name(f".{folder.name}.partial")
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    tmp = scratch / folder.name
    counts: dict[str, int] = {}
    knots = traj.robot_knots()
    try:
        with Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            latched = _latched_qos()
            conn = {topic: writer.add_connection(topic, TOPIC_TYPES[topic], typestore=ts,
                                                 offered_qos_profiles=[latched] if topic != "/tf" else [])
                    for topic in TOPIC_TYPES}  # fmt: skip
            for r in traj.robots:
                conn[f"/robot_{r.index}/plan"] = writer.add_connection(
                    f"/robot_{r.index}/plan",
                    "nav_msgs/msg/Path",
                    typestore=ts,
                    offered_qos_profiles=[latched],
                )
                conn[f"/robot_{r.index}/pose"] = writer.add_connection(
                    f"/robot_{r.index}/pose", "geometry_msgs/msg/PoseStamped", typestore=ts
                )

            def put(topic: str, ns: int, message, msgtype: str) -> None:
                writer.write(conn[topic], ns, ts.serialize_cdr(message, msgtype))
                counts[topic] = counts.get(topic, 0) + 1

            for topic, values in grids.items():
                grid = OccupancyGrid(
                    header=Header(stamp=stamp(0), frame_id="map"), info=info, data=values.ravel()
                )
                put(topic, 0, grid, "nav_msgs/msg/OccupancyGrid")
            for r, k in zip(traj.robots, knots):
                poses = [
                    PoseStamped(header=Header(stamp=stamp(int(round(t * 1e9))), frame_id="map"),
                                pose=Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=quat(h)))
                    for t, x, y, h in k.tolist()
                ]  # fmt: skip
                put(f"/robot_{r.index}/plan", 0, PathMsg(header=Header(stamp=stamp(0), frame_id="map"), poses=poses),
                    "nav_msgs/msg/Path")  # fmt: skip
            events = []
            for r, k in zip(traj.robots, knots):
                when = pose_times(k, rate)
                at = sample(k, when)
                events += [
                    (int(round(t * 1e9)), r.index, x, y, h)
                    for t, (x, y, h) in zip(when.tolist(), at.tolist())
                ]
            events.sort(key=lambda e: (e[0], e[1]))
            for ns, i, x, y, h in events:
                header = Header(stamp=stamp(ns), frame_id="map")
                q = quat(h)
                tf = TransformStamped(header=header, child_frame_id=f"robot_{i}",
                                      transform=Transform(translation=Vector3(x=x, y=y, z=0.0), rotation=q))  # fmt: skip
                put("/tf", ns, TFMessage(transforms=[tf]), "tf2_msgs/msg/TFMessage")
                pose = PoseStamped(header=header, pose=Pose(position=Point(x=x, y=y, z=0.0), orientation=q))
                put(f"/robot_{i}/pose", ns, pose, "geometry_msgs/msg/PoseStamped")
        if folder.exists():
            shutil.rmtree(folder)
        tmp.rename(folder)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return counts


def _plan_hash(plan) -> str:
    from covcli.artefacts import content_hash

    return content_hash(plan)


def track_log_to_rosbag2(log_path: str | Path, folder: str | Path) -> dict[str, int]:
    """A ``covcli track`` MCAP log (its poses) as a rosbag2 folder: ``/robot_<i>/pose`` (the
    measured pose) and ``/robot_<i>/reference`` as geometry_msgs/msg/PoseStamped, ``/tf``
    (map -> robot_<i>, measured) as tf2_msgs/msg/TFMessage, at the log's times."""
    import json

    from mcap.reader import make_reader
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    folder = Path(folder)
    if folder.exists() and not (folder.is_dir() and (folder / "metadata.yaml").is_file()):
        raise CovcliError(f"{folder} exists and is not a rosbag2 folder: give a new folder name")
    ts = get_typestore(Stores(STORE))
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quaternion, Pose = (
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
        T["geometry_msgs/msg/Pose"],
    )
    Vector3, Transform = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Transform"]
    PoseStamped, TransformStamped = (
        T["geometry_msgs/msg/PoseStamped"],
        T["geometry_msgs/msg/TransformStamped"],
    )
    TFMessage = T["tf2_msgs/msg/TFMessage"]

    def header(ns: int):
        return Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000), frame_id="map")

    scratch = folder.with_name(f".{folder.name}.partial")
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    tmp = scratch / folder.name
    counts: dict[str, int] = {}
    try:
        with open(log_path, "rb") as f, Writer(tmp, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            conns = {}

            def put(topic, msgtype, ns, message):
                if topic not in conns:
                    conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
                writer.write(conns[topic], ns, ts.serialize_cdr(message, msgtype))
                counts[topic] = counts.get(topic, 0) + 1

            try:
                messages = list(make_reader(f).iter_messages(log_time_order=True))
            except Exception as exc:  # noqa: BLE001 - the mcap reader raises many kinds for a damaged file
                raise CovcliError(
                    f"{log_path} is not a readable, finished MCAP log ({type(exc).__name__})"
                ) from None
            for _, channel, message in messages:
                topic = channel.topic
                if topic == "/tf":
                    d = json.loads(message.data)
                    tr, rot = d["translation"], d["rotation"]
                    tf = TransformStamped(
                        header=header(message.log_time), child_frame_id=d["child_frame_id"],
                        transform=Transform(translation=Vector3(x=float(tr["x"]), y=float(tr["y"]), z=0.0),
                                            rotation=Quaternion(**{k: float(rot[k]) for k in "xyzw"})))  # fmt: skip
                    put("/tf", "tf2_msgs/msg/TFMessage", message.log_time, TFMessage(transforms=[tf]))
                elif topic.endswith(("/pose", "/reference")) and topic.startswith("/robot_"):
                    d = json.loads(message.data)["pose"]
                    p, q = d["position"], d["orientation"]
                    pose = Pose(position=Point(x=float(p["x"]), y=float(p["y"]), z=0.0),
                                orientation=Quaternion(**{k: float(q[k]) for k in "xyzw"}))  # fmt: skip
                    put(topic, "geometry_msgs/msg/PoseStamped", message.log_time,
                        PoseStamped(header=header(message.log_time), pose=pose))  # fmt: skip
        if not counts:
            raise CovcliError(f"{log_path} holds no poses to put in a rosbag2")
        if folder.exists():
            shutil.rmtree(folder)
        tmp.rename(folder)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return counts
