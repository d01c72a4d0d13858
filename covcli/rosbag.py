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

#: The message definitions used (ROS 2 Humble's; these types are the same in every release).
STORE = "ros2_humble"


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


class _Bag:
    """A rosbag2 being written: its connections (made on first use), message builders in frame
    ``map``, and a count of messages per topic."""

    def __init__(self, writer, typestore):
        self.writer, self.ts, self.T = writer, typestore, typestore.types
        self.connections: dict[str, object] = {}
        self.counts: dict[str, int] = {}

    def put(self, topic: str, msgtype: str, ns: int, message, latched: bool = False) -> None:
        if topic not in self.connections:
            qos = [_latched_qos()] if latched else []
            self.connections[topic] = self.writer.add_connection(topic, msgtype, typestore=self.ts,
                                                                 offered_qos_profiles=qos)  # fmt: skip
        self.writer.write(self.connections[topic], ns, self.ts.serialize_cdr(message, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def header(self, ns: int):
        stamp = self.T["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        return self.T["std_msgs/msg/Header"](stamp=stamp, frame_id="map")

    def pose(self, x: float, y: float, quaternion):
        T = self.T
        return T["geometry_msgs/msg/Pose"](position=T["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
                                           orientation=quaternion)  # fmt: skip

    def quaternion(self, heading_deg: float | None = None, xyzw=None):
        if xyzw is None:
            h = math.radians(heading_deg) / 2
            xyzw = (0.0, 0.0, math.sin(h), math.cos(h))
        x, y, z, w = (float(v) for v in xyzw)
        return self.T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w)

    def pose_stamped(self, ns: int, x: float, y: float, quaternion):
        return self.T["geometry_msgs/msg/PoseStamped"](
            header=self.header(ns), pose=self.pose(x, y, quaternion)
        )

    def transform(self, ns: int, child: str, x: float, y: float, quaternion):
        T = self.T
        tf = T["geometry_msgs/msg/TransformStamped"](
            header=self.header(ns), child_frame_id=child,
            transform=T["geometry_msgs/msg/Transform"](translation=T["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=0.0),
                                                        rotation=quaternion))  # fmt: skip
        return T["tf2_msgs/msg/TFMessage"](transforms=[tf])


def _write_bag(folder: str | Path, fill) -> dict[str, int]:
    """Write a rosbag2 folder with ``fill(bag)``: under a hidden folder beside the target, with the
    target's name (the storage file inside is named after its folder), moved into place once
    complete, so a failure leaves no half-written bag. Topic -> messages."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    folder = Path(folder)
    if str(folder) == "-":
        raise CovcliError("a rosbag2 is a folder: give a folder name, not '-'")
    if folder.exists() and not (folder.is_dir() and (folder / "metadata.yaml").is_file()):
        raise CovcliError(f"{folder} exists and is not a rosbag2 folder: give a new folder name")
    parent = folder.parent if str(folder.parent) else Path(".")
    if not parent.is_dir():
        raise CovcliError(f"cannot write {folder}: folder {parent} does not exist")
    scratch = folder.with_name(f".{folder.name}.partial")
    if scratch.exists():
        shutil.rmtree(scratch)
    scratch.mkdir()
    try:
        with Writer(scratch / folder.name, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
            bag = _Bag(writer, get_typestore(Stores(STORE)))
            fill(bag)
        if not bag.counts:
            raise CovcliError("nothing to put in the rosbag2")
        if folder.exists():
            shutil.rmtree(folder)
        (scratch / folder.name).rename(folder)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return bag.counts


def write_rosbag2(folder: str | Path, plan, traj, rate: float | None = None) -> dict[str, int]:
    """Write the mission as a rosbag2 folder (replaced only once complete); topic -> messages."""
    from covcli.artefacts import content_hash
    from covcli.mcap_io import DEFAULT_RATE, effective_rate, pose_events

    if len(traj.robots) != len(plan.robots) or traj.inputs.get("plan") not in (None, content_hash(plan)):
        raise CovcliError("the trajectory was not made from this plan (its 'inputs.plan' hash differs)")
    rate = effective_rate(traj, DEFAULT_RATE if rate is None else rate)
    g = plan.grid
    a = np.array(plan.assignment)
    n = len(plan.robots)
    regions = np.full(a.shape, -1, dtype=np.int8)
    for i in range(n):
        regions[a == i] = region_value(i, n)
    grids = {"/map": np.where(a >= 0, 0, 100).astype(np.int8), "/regions": regions}
    knots = traj.robot_knots()

    def fill(bag: _Bag) -> None:
        T = bag.T
        info = T["nav_msgs/msg/MapMetaData"](map_load_time=bag.header(0).stamp, resolution=float(g.cell_size),
                                             width=g.nx, height=g.ny,
                                             origin=bag.pose(g.xmin, g.ymin, bag.quaternion(0.0)))  # fmt: skip
        for topic, values in grids.items():
            grid = T["nav_msgs/msg/OccupancyGrid"](header=bag.header(0), info=info, data=values.ravel())
            bag.put(topic, "nav_msgs/msg/OccupancyGrid", 0, grid, latched=True)
        for r, k in zip(traj.robots, knots):
            poses = [
                bag.pose_stamped(int(round(t * 1e9)), x, y, bag.quaternion(h)) for t, x, y, h in k.tolist()
            ]
            path = T["nav_msgs/msg/Path"](header=bag.header(0), poses=poses)
            bag.put(f"/robot_{r.index}/plan", "nav_msgs/msg/Path", 0, path, latched=True)
        for ns, i, x, y, h in pose_events(traj, rate):
            q = bag.quaternion(h)
            bag.put("/tf", "tf2_msgs/msg/TFMessage", ns, bag.transform(ns, f"robot_{i}", x, y, q))
            bag.put(f"/robot_{i}/pose", "geometry_msgs/msg/PoseStamped", ns, bag.pose_stamped(ns, x, y, q))

    return _write_bag(folder, fill)


def track_log_to_rosbag2(log_path: str | Path, folder: str | Path) -> dict[str, int]:
    """A ``covcli track`` MCAP log (its poses) as a rosbag2 folder: ``/robot_<i>/pose`` (the
    measured pose) and ``/robot_<i>/reference`` as geometry_msgs/msg/PoseStamped, ``/tf``
    (map -> robot_<i>, measured) as tf2_msgs/msg/TFMessage, at the log's times."""
    import json

    from mcap.reader import make_reader

    try:
        with open(log_path, "rb") as f:
            messages = [(channel.topic, message.log_time, message.data)
                        for _, channel, message in make_reader(f).iter_messages(log_time_order=True)]  # fmt: skip
    except OSError as exc:
        raise CovcliError(f"cannot read {log_path}: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001 - the mcap reader raises many kinds for a damaged file
        raise CovcliError(f"{log_path} is not a readable, finished MCAP log ({type(exc).__name__})") from None

    def fill(bag: _Bag) -> None:
        for topic, ns, data in messages:
            if topic == "/tf":
                d = json.loads(data)
                q = bag.quaternion(xyzw=[d["rotation"][k] for k in "xyzw"])
                bag.put("/tf", "tf2_msgs/msg/TFMessage", ns,
                        bag.transform(ns, d["child_frame_id"], d["translation"]["x"], d["translation"]["y"], q))  # fmt: skip
            elif topic.startswith("/robot_") and topic.endswith(("/pose", "/reference")):
                d = json.loads(data)["pose"]
                q = bag.quaternion(xyzw=[d["orientation"][k] for k in "xyzw"])
                bag.put(topic, "geometry_msgs/msg/PoseStamped", ns,
                        bag.pose_stamped(ns, d["position"]["x"], d["position"]["y"], q))  # fmt: skip

    try:
        return _write_bag(folder, fill)
    except CovcliError as exc:
        if str(exc) == "nothing to put in the rosbag2":
            raise CovcliError(f"{log_path} holds no poses to put in a rosbag2") from None
        raise
