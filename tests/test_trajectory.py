"""Trajectories and MCAP files: spacing, speed and turn limits, collisions, Foxglove layouts."""

from __future__ import annotations

import base64
import json
import math

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from covcli import CovcliError
from covcli.divide import divide
from covcli.maps import MapModel, load_map
from covcli.mcap_io import SCHEMAS, write_mcap
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.trajectory import trajectory, waypoint_positions

from .conftest import ARENA


@pytest.fixture(scope="module")
def arena_plan():
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    return plan(divide(mm, mm.start_sets["good"]))


def _columns(robot):
    return np.array(robot.t), np.array(robot.x), np.array(robot.y), np.array(robot.heading)


def test_setpoints_are_evenly_spaced_at_the_speed(arena_plan):
    traj = trajectory(arena_plan, speed=0.1, dt=0.02)
    for r, pr in zip(traj.robots, arena_plan.robots):
        t, x, y, h = _columns(r)
        assert np.allclose(np.diff(t), 0.02)
        step = np.hypot(np.diff(x), np.diff(y))
        assert step.max() <= 0.1 * 0.02 + 2e-6  # never faster than the speed
        # along straight stretches the spacing is exactly speed * dt
        assert np.median(step) == pytest.approx(0.002, abs=2e-6)
        pts = waypoint_positions(arena_plan, pr)
        length = np.hypot(*np.diff(pts, axis=0).T).sum()
        assert r.mission_time == pytest.approx(length / 0.1, abs=1e-5)
        assert (x[-1], y[-1]) == pytest.approx(tuple(pts[-1]), abs=1e-6)
        # the heading points along the motion
        moving = step > 1e-4
        direction = np.degrees(np.arctan2(np.diff(y), np.diff(x)))
        gap = np.abs((direction - h[1:] + 180) % 360 - 180)[moving]
        assert np.percentile(gap, 95) < 1e-3


def test_turns_take_time_at_the_turn_rate(arena_plan):
    fast = trajectory(arena_plan)
    slow = trajectory(arena_plan, max_turn_rate=90.0)
    assert slow.makespan > fast.makespan
    for r in slow.robots:
        t, x, y, h = _columns(r)
        dh = np.abs((np.diff(h) + 180) % 360 - 180)
        assert dh.max() <= 90.0 * 0.02 + 1e-3  # the turn-rate limit
        turning = dh > 1e-6
        moved = np.hypot(np.diff(x), np.diff(y))[turning]
        # turning in place: only a step that ends a turn and starts a segment moves (at most speed * dt)
        assert moved.max() <= 0.1 * 0.02 + 2e-6 and np.mean(moved < 1e-9) > 0.8


def test_bad_parameters(arena_plan):
    for kwargs in ({"speed": 0}, {"dt": -1}, {"max_turn_rate": 0}, {"speed": math.nan}):
        with pytest.raises(CovcliError):
            trajectory(arena_plan, **kwargs)


def test_crossing_robots_are_refused():
    # two robots in an open room, paths crossed by hand: robot 0 walks into robot 1's start
    model = MapModel(name="room", format="covcli-yaml", bounds=(0, 0, 2, 1), boundary_is_wall=False)
    mm = movement_map(model, cell_size=0.5, robot_radius=0.2)
    p = plan(divide(mm, [(0.25, 0.25, 0.0), (1.75, 0.25, 180.0)]))
    crossed = p.model_copy(deep=True)
    crossed.robots[0].waypoints = [(0, 0), (1, 0), (2, 0), (3, 0)]
    crossed.robots[1].waypoints = [(3, 0), (2, 0), (1, 0), (0, 0)]
    # head-on in a corridor one cell wide, each through the other's start: no wait can resolve it
    with pytest.raises(CovcliError, match=r"robots [01] and [01] come within .* no waits resolve it"):
        trajectory(crossed)
    ok = trajectory(p)
    assert ok.min_robot_distance >= 0.4 - 1e-9


def test_mcap_file_is_valid_and_follows_the_foxglove_layouts(tmp_path, arena_plan):
    from mcap.reader import make_reader

    traj = trajectory(arena_plan, max_turn_rate=120.0, dt=0.2)
    path = tmp_path / "t.mcap"
    write_mcap(path, arena_plan, traj, {"plan.json": arena_plan, "trajectory.json": traj})
    counts = {}
    validators = {name: jsonschema.Draft202012Validator(schema) for name, schema in SCHEMAS.items()}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        summary = reader.get_summary()
        for schema, channel, message in reader.iter_messages():
            assert schema.encoding == "jsonschema" and channel.message_encoding == "json"
            data = json.loads(message.data)
            assert json.loads(schema.data) == SCHEMAS[schema.name]
            validators[schema.name].validate(data)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if schema.name == "foxglove.Grid":
                raw = base64.b64decode(data["data"])
                assert data["row_stride"] == data["cell_stride"] * data["column_count"]
                assert len(raw) == data["row_stride"] * arena_plan.grid.ny
                assert [f["name"] for f in data["fields"]][:4] == ["red", "green", "blue", "alpha"]
                assert data["cell_size"] == {"x": 0.5, "y": 0.5}
            if schema.name == "foxglove.SceneUpdate":
                lines = [e["lines"][0] for e in data["entities"]]
                assert [len(li["points"]) for li in lines] == [len(r.waypoints) for r in arena_plan.robots]
                assert all(li["type"] == 0 for li in lines)  # LINE_STRIP
        attachments = {a.name: a.data for a in reader.iter_attachments()}
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
    assert counts["/tf"] == sum(r.setpoints for r in traj.robots)
    assert all(counts[f"/robot_{r.index}/pose"] == r.setpoints for r in traj.robots)
    assert json.loads(attachments["trajectory.json"])["kind"] == "covcli.trajectory"
    assert json.loads(metadata["covcli"]["params"]) == {
        "clearance": 0.0,
        "dt": 0.2,
        "max_turn_rate": 120.0,
        "smooth": None,
        "speed": 0.1,
    }
    assert summary.statistics.message_count == sum(counts.values())
    # reproducible
    again = tmp_path / "u.mcap"
    write_mcap(again, arena_plan, traj, {"plan.json": arena_plan, "trajectory.json": traj})
    assert again.read_bytes() == path.read_bytes()


def test_trajectory_cli(run_cli, tmp_path):
    mm, d, p, t, m = (tmp_path / n for n in ("mm.json", "d.json", "p.json", "t.json", "t.mcap"))
    run_cli("movemap", ARENA, "-o", mm, "--cell-size", "0.5", "-q")
    run_cli("divide", mm, "--start-set", "good", "-o", d, "-q")
    run_cli("plan", d, "-o", p, "-q", "--heuristics", "vertical")
    result = run_cli("trajectory", p, "-o", t, "--mcap", m, "--max-turn-rate", "90", "--dt", "0.1")
    assert result.exit_code == 0 and "makespan" in result.stderr, result.stderr
    assert json.loads(t.read_text())["kind"] == "covcli.trajectory" and m.stat().st_size > 1000
    bad = run_cli("trajectory", p, "-o", tmp_path / "x.json", "--mcap", "-")
    assert bad.exit_code == 1 and "real, seekable file" in bad.stderr and not (tmp_path / "x.json").exists()
    bad = run_cli("trajectory", d, "-o", tmp_path / "x.json")
    assert bad.exit_code == 1 and "a covcli.plan artefact is needed" in bad.stderr
    bad = run_cli("trajectory", p, "-o", tmp_path / "x.json", "--speed", "0")
    assert bad.exit_code == 1 and "speed must be a positive number" in bad.stderr


@pytest.mark.parametrize("radius", [0.05, 0.1, 0.25])
def test_smoothing_never_leaves_the_legal_corridor(arena_plan, radius):
    from covcli.maps import map_model_from_artefact
    from covcli.movemap import segments_clear

    sharp = trajectory(arena_plan, max_turn_rate=120.0)
    smooth = trajectory(arena_plan, max_turn_rate=120.0, smooth=radius)
    assert sum(r.corners_smoothed for r in smooth.robots) > 0
    model = map_model_from_artefact(arena_plan)
    g = arena_plan.grid
    a = np.array(arena_plan.assignment)
    for r, rs in zip(smooth.robots, sharp.robots):
        t, x, y, h = _columns(r)
        ix = np.floor((x - g.xmin) / g.cell_size).astype(int)
        iy = np.floor((y - g.ymin) / g.cell_size).astype(int)
        assert (a[iy, ix] == r.index).all(), "a setpoint left the robot's region"
        pts = np.stack([x, y], axis=1)
        moving = np.hypot(*np.diff(pts, axis=0).T) > 1e-9
        assert segments_clear(model, pts[:-1][moving], pts[1:][moving], arena_plan.robot_radius).all()
        step = np.hypot(np.diff(x), np.diff(y))
        assert step.max() <= 0.1 * 0.02 + 2e-6  # still never faster than the speed
        dh = np.abs((np.diff(h) + 180) % 360 - 180)
        assert dh.max() <= 120.0 * 0.02 + 1e-3  # still within the turn rate
        assert r.mission_time <= rs.mission_time + 1e-6  # rounding corners saves turning time
        assert (
            r.corners_smoothed + r.corners_sharp == rs.corners_smoothed + rs.corners_sharp
            or rs.corners_sharp == 0
        )


def test_smoothing_keeps_unsafe_corners_sharp():
    from covcli.trajectory import smooth_corners

    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    out, rolling, done, sharp = smooth_corners(pts, 0.3, lambda p: True, None, 0.1)
    assert done == 1 and sharp == 0 and len(out) == 2 + 33
    centre = np.array([0.7, 0.3])
    assert np.allclose(np.hypot(*(out[1:-1] - centre).T), 0.3)  # on the arc, tangent at both ends
    out, rolling, done, sharp = smooth_corners(pts, 0.3, lambda p: False, None, 0.1)
    assert done == 0 and sharp == 1 and np.array_equal(out, pts)
    out, _, done, sharp = smooth_corners(pts, 0.8, lambda p: True, None, 0.1)  # does not fit half a segment
    assert done == 0 and sharp == 1
    out, _, done, sharp = smooth_corners(pts, 0.3, lambda p: True, 10.0, 0.1)  # 0.1/0.3 rad/s = 19 deg/s > 10
    assert done == 0 and sharp == 1


@settings(max_examples=300, deadline=None)
@given(
    ns=st.integers(0, 10**13),
    index=st.integers(0, 63),
    x=st.floats(-1e4, 1e4, allow_nan=False),
    y=st.floats(-1e4, 1e4, allow_nan=False),
    heading=st.floats(-360, 360, allow_nan=False),
)
def test_fast_setpoint_messages_are_the_json_of_the_plain_ones(ns, index, x, y, heading):
    """The MCAP writer formats its per-setpoint messages directly; they must be byte for byte the
    json.dumps (sorted keys, compact) of the Foxglove messages built as dicts."""
    from covcli.mcap_io import _dumps, _quat, _setpoint_messages

    stamp = {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}
    position = {"x": x, "y": y, "z": 0.0}
    rotation = _quat(heading)
    tf = {"timestamp": stamp, "parent_frame_id": "map", "child_frame_id": f"robot_{index}",
          "translation": position, "rotation": rotation}  # fmt: skip
    pose = {"timestamp": stamp, "frame_id": "map", "pose": {"position": position, "orientation": rotation}}
    assert _setpoint_messages(ns, index, x, y, heading) == (_dumps(tf), _dumps(pose))
