"""Formats other tools use: CSV, GeoJSON and setpoint exports read back by plain readers; GeoJSON
and WKT maps written by shapely; ROS maps as Nav2 reads them; units for Moving AI maps."""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np
import pytest

from covcli import CovcliError
from covcli.divide import divide
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.trajectory import setpoints, trajectory, waypoint_positions

from .conftest import ARENA


@pytest.fixture(scope="module")
def arena_artefacts():
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    d = divide(mm, mm.start_sets["good"])
    p = plan(d)
    return d, p, trajectory(p, max_turn_rate=90.0)


# ------------------------------------------------------------------------------ exports


def test_trajectory_csv_reads_back_as_the_setpoints(arena_artefacts):
    from covcli.export import to_csv

    _, _, traj = arena_artefacts
    rows = list(csv.DictReader(io.StringIO(to_csv(traj, dt=0.5))))
    sampled = setpoints(traj, 0.5)
    assert list(rows[0]) == ["robot", "t", "x", "y", "yaw"]
    assert len(rows) == sum(r.setpoints for r in sampled.robots)
    for r in sampled.robots:
        mine = [row for row in rows if int(row["robot"]) == r.index]
        assert [float(row["t"]) for row in mine] == r.t
        assert [float(row["x"]) for row in mine] == r.x and [float(row["y"]) for row in mine] == r.y
        yaw = np.array([float(row["yaw"]) for row in mine])
        assert np.allclose(yaw, np.radians(r.heading), atol=1e-6) and np.abs(yaw).max() <= math.pi + 1e-6
    one = list(csv.reader(io.StringIO(to_csv(traj, dt=0.5, robot=2))))
    assert one[0] == ["t", "x", "y", "yaw"] and len(one) - 1 == sampled.robots[2].setpoints
    assert [row[1:] for row in csv.reader(io.StringIO(to_csv(traj, dt=0.5))) if row[0] == "2"] == one[1:]


def test_csv_of_one_robot_counts_its_own_setpoints(arena_artefacts, monkeypatch):
    """The setpoint cap counts the robot asked for, not the whole team."""
    import covcli.trajectory as trajectory_stage
    from covcli.export import to_csv

    _, _, traj = arena_artefacts
    counts = [r.setpoints for r in setpoints(traj, 0.5).robots]
    monkeypatch.setattr(trajectory_stage, "MAX_SETPOINTS", max(counts))
    with pytest.raises(CovcliError, match="choose a larger --dt"):
        to_csv(traj, dt=0.5)
    assert len(to_csv(traj, dt=0.5, robot=0).splitlines()) == counts[0] + 1
    with pytest.raises(CovcliError, match="robots 0 to 2"):
        to_csv(traj, dt=0.5, robot=3)


def test_plan_csv_lists_the_waypoint_centres(arena_artefacts):
    from covcli.export import to_csv

    _, p, _ = arena_artefacts
    rows = list(csv.reader(io.StringIO(to_csv(p, robot=1))))
    assert rows[0] == ["x", "y"]
    assert np.allclose(np.array(rows[1:], dtype=float), waypoint_positions(p, p.robots[1]))
    with pytest.raises(CovcliError, match="robots 0 to 2"):
        to_csv(p, robot=3)


def test_geojson_export_reads_back_with_shapely(arena_artefacts):
    import shapely
    from shapely.geometry import shape

    from covcli.export import to_geojson

    d, p, traj = arena_artefacts
    data = json.loads(to_geojson(p))
    assert data["type"] == "FeatureCollection" and data["name"] == "jetbot-arena"
    by_kind = {}
    for f in data["features"]:
        by_kind.setdefault(f["properties"]["kind"], []).append(f)
    a = np.array(p.assignment)
    cell = p.grid.cell_size
    regions = {f["properties"]["robot"]: shape(f["geometry"]) for f in by_kind["region"]}
    for r in p.robots:
        region = regions[r.index]
        assert region.is_valid and region.area == pytest.approx(np.count_nonzero(a == r.index) * cell**2)
        # every cell centre of the region is inside its polygon, no other robot's is
        ys, xs = np.nonzero(a >= 0)
        centres = shapely.points(p.grid.xmin + (xs + 0.5) * cell, p.grid.ymin + (ys + 0.5) * cell)
        assert np.array_equal(shapely.contains(region, centres), a[ys, xs] == r.index)
    paths = {f["properties"]["robot"]: f["geometry"] for f in by_kind["path"]}
    for r in p.robots:
        assert np.allclose(paths[r.index]["coordinates"], waypoint_positions(p, r))
    starts = {f["properties"]["robot"]: f for f in by_kind["start"]}
    assert [starts[r.index]["geometry"]["coordinates"] for r in p.robots] == [
        list(r.pose[:2]) for r in p.robots
    ]
    # a division has regions and starts; a trajectory paths (its knots) and starts
    assert {f["properties"]["kind"] for f in json.loads(to_geojson(d))["features"]} == {"region", "start"}
    t_data = json.loads(to_geojson(traj))
    line = shape(next(f for f in t_data["features"] if f["properties"]["kind"] == "path")["geometry"])
    assert line.length == pytest.approx(traj.robots[0].mission_time * 0.1 - 0, rel=0.2)


def test_export_cli(run_cli, tmp_path):
    out = tmp_path / "run"
    assert run_cli("run", ARENA, "-o", out, "--start-set", "good", "--cell-size", "0.5", "--no-pictures",
                   "--no-cache", "-q").exit_code == 0  # fmt: skip
    sp = tmp_path / "sp.json"
    result = run_cli("export", out / "trajectory.json", "--format", "setpoints", "-o", sp, "--dt", "0.1")
    assert result.exit_code == 0, result.stderr
    data = json.loads(sp.read_text())
    assert data["version"] == 1 and data["params"]["dt"] == 0.1
    assert run_cli("diff", out / "trajectory.json", sp).stdout.count("trajectories changed") == 0
    result = run_cli("export", out / "plan.json", "-f", "geojson", "-o", "-")
    assert result.exit_code == 0 and json.loads(result.stdout)["type"] == "FeatureCollection"
    bad = run_cli("export", out / "movemap.json", "-f", "csv", "-o", tmp_path / "x.csv")
    assert (
        bad.exit_code == 1
        and "needs a trajectory or a plan" in bad.stderr
        and not (tmp_path / "x.csv").exists()
    )
    bad = run_cli("export", out / "plan.json", "-f", "pdf", "-o", tmp_path / "x.pdf")
    assert bad.exit_code == 2 and not (tmp_path / "x.pdf").exists()


# ------------------------------------------------------------------------------ vector maps


def _room_yaml(tmp_path):
    path = tmp_path / "room.yaml"
    path.write_text(
        "bounds: {xmin: 0, ymin: 0, xmax: 4, ymax: 3}\nobstacles:\n  - [[1, 1], [2, 1], [2, 2], [1, 2]]\n"
        "walls:\n  - {points: [[3, 0], [3, 2]], width: 0.05}\n"
    )
    return path


def test_geojson_map_written_by_shapely_reads_as_the_covcli_map(tmp_path):
    import shapely

    features = [
        {"type": "Feature", "properties": {"role": "boundary"}, "geometry": json.loads(shapely.to_geojson(shapely.box(0, 0, 4, 3)))},
        {"type": "Feature", "properties": {}, "geometry": json.loads(shapely.to_geojson(shapely.box(1, 1, 2, 2)))},
        {"type": "Feature", "properties": {"width": 0.05},
         "geometry": json.loads(shapely.to_geojson(shapely.LineString([(3, 0), (3, 2)])))},
        {"type": "Feature", "properties": {"heading": 90, "start_set": "dock"},
         "geometry": json.loads(shapely.to_geojson(shapely.Point(0.25, 0.25)))},
    ]  # fmt: skip
    path = tmp_path / "room.geojson"
    path.write_text(json.dumps({"type": "FeatureCollection", "name": "room", "features": features}))
    model = load_map(path)
    assert (
        model.format == "geojson"
        and model.name == "room"
        and model.start_sets == {"dock": [(0.25, 0.25, 90.0)]}
    )
    mine = movement_map(model, cell_size=0.25, robot_radius=0.1)
    reference = movement_map(load_map(_room_yaml(tmp_path)), cell_size=0.25, robot_radius=0.1)
    assert mine.free == reference.free and mine.moves == reference.moves
    for bad, message in (
        ({"type": "Feature", "properties": {"role": "wall"}, "geometry": features[2]["geometry"]}, "needs a 'width'"),
        ({"type": "Feature", "properties": {"role": "lake"}, "geometry": features[1]["geometry"]}, "role must be"),
        ({"type": "Feature", "properties": {}, "geometry": {"type": "Polygon", "coordinates": [[[0, 0], [1, 1], [1, 0], [0, 1], [0, 0]]]}}, "invalid geometry"),
    ):  # fmt: skip
        path.write_text(json.dumps({"type": "FeatureCollection", "features": [features[0], bad]}))
        with pytest.raises(CovcliError, match=message):
            load_map(path)


def test_wkt_field_with_holes_reads_as_the_covcli_map(tmp_path):
    import shapely

    field = shapely.box(0, 0, 4, 3).difference(shapely.box(1, 1, 2, 2))
    path = tmp_path / "field.wkt"
    path.write_text(shapely.to_wkt(field))
    model = load_map(path)
    assert model.format == "wkt" and len(model.polygons) == 1
    mine = movement_map(model, cell_size=0.25, robot_radius=0.1)
    yaml_path = tmp_path / "hole.yaml"
    yaml_path.write_text(
        "bounds: {xmin: 0, ymin: 0, xmax: 4, ymax: 3}\nobstacles:\n  - [[1, 1], [2, 1], [2, 2], [1, 2]]\n"
    )
    reference = movement_map(load_map(yaml_path), cell_size=0.25, robot_radius=0.1)
    assert mine.free == reference.free and mine.moves == reference.moves
    path.write_text("LINESTRING (0 0, 1 1)")
    with pytest.raises(CovcliError, match="POLYGON or MULTIPOLYGON"):
        load_map(path)


# ------------------------------------------------------------------------------ ROS maps as Nav2 reads them


def _ros_map(tmp_path, image, **keys):
    from PIL import Image

    Image.fromarray(image).save(tmp_path / "m.png")
    lines = [
        "image: m.png",
        "resolution: 0.1",
        "origin: [0, 0, 0]",
        "occupied_thresh: 0.65",
        "free_thresh: 0.196",
    ]
    lines += [f"{k}: {v}" for k, v in keys.items()]
    (tmp_path / "m.yaml").write_text("\n".join(lines) + "\n")
    return tmp_path / "m.yaml"


def test_negate_as_a_boolean_or_a_number(tmp_path):
    grey = np.full((20, 30), 254, dtype=np.uint8)
    grey[5:8, 5:25] = 0
    as_int = load_map(_ros_map(tmp_path, grey, negate=1)).raster.blocked.copy()
    assert np.array_equal(load_map(_ros_map(tmp_path, grey, negate="true")).raster.blocked, as_int)
    assert np.array_equal(load_map(_ros_map(tmp_path, grey, negate="false")).raster.blocked, ~as_int)
    assert np.array_equal(load_map(_ros_map(tmp_path, grey, negate=0)).raster.blocked, ~as_int)
    with pytest.raises(CovcliError, match="'negate' must be 0, 1, false or true"):
        load_map(_ros_map(tmp_path, grey, negate="maybe"))


def test_obstacles_drawn_with_alpha(tmp_path, run_cli):
    rgba = np.zeros((20, 30, 4), dtype=np.uint8)  # transparent black canvas
    rgba[5:8, 5:25] = (0, 0, 0, 255)  # an opaque black wall
    plain = load_map(_ros_map(tmp_path, rgba))
    assert not (~plain.raster.blocked).any() and "no pixel of m.png is free" in plain.warnings[0]
    assert "transparent-is-free" in plain.warnings[0]
    result = run_cli(
        "movemap",
        tmp_path / "m.yaml",
        "-o",
        tmp_path / "mm.json",
        "--cell-size",
        "0.2",
        "--robot-radius",
        "0.1",
    )
    assert (
        result.exit_code == 0
        and "warning: m.yaml: no pixel" in result.stderr
        and "no free cell" in result.stderr
    )
    free = load_map(_ros_map(tmp_path, rgba, alpha="transparent-is-free")).raster.blocked
    want = np.zeros((20, 30), dtype=bool)
    want[5:8, 5:25] = True
    assert np.array_equal(free[::-1], want)
    blocked = load_map(_ros_map(tmp_path, rgba, alpha="transparent-is-blocked")).raster.blocked
    assert blocked.all()
    with pytest.raises(CovcliError, match="'alpha' must be one of"):
        load_map(_ros_map(tmp_path, rgba, alpha="opaque"))


# ------------------------------------------------------------------------------ Moving AI units


def test_moving_ai_scale(tmp_path, run_cli):
    path = tmp_path / "tiny.map"
    path.write_text("type octile\nheight 3\nwidth 4\nmap\n....\n.@@.\n....\n")
    plain = load_map(path)
    assert plain.bounds == (0.0, 0.0, 4.0, 3.0) and "no scale" in plain.warnings[0]
    scaled = load_map(path, map_scale=0.5)
    assert scaled.bounds == (0.0, 0.0, 2.0, 1.5) and not scaled.warnings
    assert scaled.cell_size == 0.5 and scaled.robot_radius == 0.125
    a, b = movement_map(plain), movement_map(scaled)
    assert a.free == b.free and a.moves == b.moves and b.grid.cell_size == 0.5
    with pytest.raises(CovcliError, match="Moving AI maps only"):
        load_map(ARENA, map_scale=0.5)
    with pytest.raises(CovcliError, match="positive number of metres per character"):
        load_map(path, map_scale=-1)
    result = run_cli("movemap", path, "-o", tmp_path / "mm.json", "--map-scale", "0.5")
    assert result.exit_code == 0 and "warning" not in result.stderr
    assert json.loads((tmp_path / "mm.json").read_text())["grid"]["cell_size"] == 0.5
    result = run_cli("movemap", path, "-o", tmp_path / "mm.json")
    assert "warning: tiny.map: Moving AI maps have no scale" in result.stderr


# ------------------------------------------------------------------------------ rosbag2


def test_rosbag2_reads_back_with_rosbags(arena_artefacts, tmp_path, run_cli):
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from covcli.artefacts import save_artefact
    from covcli.rosbag import region_value
    from covcli.trajectory import sample

    _, p, traj = arena_artefacts
    save_artefact(p, tmp_path / "plan.json")
    save_artefact(traj, tmp_path / "trajectory.json")
    bag = tmp_path / "bag"
    result = run_cli("export", tmp_path / "trajectory.json", "-f", "rosbag2", "--plan", tmp_path / "plan.json",
                     "-o", bag, "--rate", "2")  # fmt: skip
    assert result.exit_code == 0, result.stderr
    assert (bag / "metadata.yaml").is_file() and not list(tmp_path.glob(".*partial*"))
    a = np.array(p.assignment)
    knots = traj.robot_knots()
    want_types = {"/map": "nav_msgs/msg/OccupancyGrid", "/regions": "nav_msgs/msg/OccupancyGrid",
                  "/tf": "tf2_msgs/msg/TFMessage"}  # fmt: skip
    for r in traj.robots:
        want_types[f"/robot_{r.index}/plan"] = "nav_msgs/msg/Path"
        want_types[f"/robot_{r.index}/pose"] = "geometry_msgs/msg/PoseStamped"
    poses = {r.index: [] for r in traj.robots}
    tf_frames = set()
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == want_types
        for conn, ns, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic in ("/map", "/regions"):
                assert (msg.info.width, msg.info.height) == (p.grid.nx, p.grid.ny)
                assert msg.info.resolution == p.grid.cell_size and msg.header.frame_id == "map"
                assert (msg.info.origin.position.x, msg.info.origin.position.y) == (p.grid.xmin, p.grid.ymin)
                grid = np.asarray(msg.data).reshape(a.shape)
                if conn.topic == "/map":
                    assert np.array_equal(grid, np.where(a >= 0, 0, 100))
                else:
                    for i in range(len(p.robots)):
                        assert (grid[a == i] == region_value(i, len(p.robots))).all()
                    assert (grid[a < 0] == -1).all()
            elif conn.topic.endswith("/plan"):
                i = int(conn.topic.split("_")[1].split("/")[0])
                got = np.array([(q.header.stamp.sec + q.header.stamp.nanosec / 1e9, q.pose.position.x,
                                 q.pose.position.y) for q in msg.poses])  # fmt: skip
                assert np.allclose(got, knots[i][:, :3], atol=1e-9)
            elif conn.topic == "/tf":
                (tf,) = msg.transforms
                assert (
                    tf.header.frame_id == "map"
                    and tf.header.stamp.sec * 10**9 + tf.header.stamp.nanosec == ns
                )
                tf_frames.add(tf.child_frame_id)
            else:
                i = int(conn.topic.split("_")[1].split("/")[0])
                q = msg.pose.orientation
                poses[i].append(
                    (
                        ns / 1e9,
                        msg.pose.position.x,
                        msg.pose.position.y,
                        math.degrees(2 * math.atan2(q.z, q.w)),
                    )
                )
    assert tf_frames == {f"robot_{r.index}" for r in traj.robots}
    for i, rows in poses.items():
        rows = np.array(rows)
        want = sample(knots[i], rows[:, 0])
        assert np.abs(rows[:, 1:3] - want[:, :2]).max() < 1e-9
        assert np.abs((rows[:, 3] - want[:, 2] + 180) % 360 - 180).max() < 1e-6
        assert len(rows) >= knots[i].shape[0] - 1 and np.diff(rows[:, 0]).max() <= 0.5 + 1e-9
    bad = run_cli("export", tmp_path / "trajectory.json", "-f", "rosbag2", "-o", tmp_path / "b2")
    assert bad.exit_code == 1 and "--plan" in bad.stderr and not (tmp_path / "b2").exists()
    (tmp_path / "taken").write_text("x")
    bad = run_cli("export", tmp_path / "trajectory.json", "-f", "rosbag2", "--plan", tmp_path / "plan.json",
                  "-o", tmp_path / "taken")  # fmt: skip
    assert bad.exit_code == 1 and "not a rosbag2 folder" in bad.stderr
