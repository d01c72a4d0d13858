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
from covcli.mcap_io import DEFAULT_RATE, SCHEMAS, pose_times, write_mcap
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.trajectory import setpoints, trajectory, waypoint_positions

from .conftest import ARENA


@pytest.fixture(scope="module")
def arena_plan():
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    return plan(divide(mm, mm.start_sets["good"]))


def _columns(robot):
    """A robot's setpoints (version 1) or knots (version 2) as four arrays."""
    return np.array(robot.t), np.array(robot.x), np.array(robot.y), np.array(robot.heading)


def test_setpoints_are_evenly_spaced_at_the_speed(arena_plan):
    traj = setpoints(trajectory(arena_plan, speed=0.1, dt=0.02))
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
    slow = setpoints(trajectory(arena_plan, max_turn_rate=90.0))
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
    # a pose at every knot and DEFAULT_RATE per second between them
    expected = {r.index: len(pose_times(k, DEFAULT_RATE)) for r, k in zip(traj.robots, traj.robot_knots())}
    assert counts["/tf"] == sum(expected.values())
    assert all(counts[f"/robot_{i}/pose"] == n for i, n in expected.items())
    assert all(
        r.knots < n < r.knots + DEFAULT_RATE * r.mission_time + 2
        for r, n in zip(traj.robots, expected.values())
    )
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

    sharp = setpoints(trajectory(arena_plan, max_turn_rate=120.0))
    smooth = setpoints(trajectory(arena_plan, max_turn_rate=120.0, smooth=radius))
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


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.integers(0, 10**13),
            st.integers(0, 63),
            st.floats(-1e4, 1e4, allow_nan=False),
            st.floats(-1e4, 1e4, allow_nan=False),
            st.floats(-3600, 3600, allow_nan=False),
        ),
        min_size=1,
        max_size=20,
    )
)
def test_pose_rows_read_back_as_the_plain_messages(events):
    """The MCAP writer formats its pose and transform messages as rows of one width; each must read
    back (json) as the Foxglove message built as a dict, numbers to within 1e-9."""
    from covcli.mcap_io import _pose_rows, pose_message, transform_message

    ns = np.array([e[0] for e in events], dtype=np.int64)
    robot = np.array([e[1] for e in events])
    poses = np.array([e[2:] for e in events], dtype=np.float64)
    tf, pose = _pose_rows(ns, robot, poses)
    assert tf.shape == pose.shape == (len(events), tf.shape[1])

    def close(a, b):
        if isinstance(b, dict):
            return a.keys() == b.keys() and all(close(a[k], b[k]) for k in b)
        if isinstance(b, float):
            return isinstance(a, (int, float)) and abs(a - b) <= 1e-9 * max(1.0, abs(b))
        return a == b and type(a) is type(b)

    for row_tf, row_pose, (t, i, x, y, h) in zip(tf, pose, events):
        seconds = t / 1e9
        want_tf = transform_message(seconds, f"robot_{i}", x, y, h % 360.0)
        want_pose = pose_message(seconds, x, y, h % 360.0)
        want_tf["timestamp"] = want_pose["timestamp"] = {"sec": t // 10**9, "nsec": t % 10**9}
        assert close(json.loads(bytes(row_tf)), want_tf)
        assert close(json.loads(bytes(row_pose)), want_pose)


# ------------------------------------------------------------------------------ knots (version 2)


def _plain_knots(plan, robot, turn_rate=None):
    """Reference: a robot's motion as the straightforward knots (one turn and one segment per
    waypoint, nothing merged), for a plan without waits or smoothing."""
    from covcli.trajectory import _knots

    return _knots(waypoint_positions(plan, robot), robot.pose[2], 0.1, turn_rate)


@pytest.mark.parametrize("turn_rate", [None, 90.0])
@pytest.mark.parametrize("dt", [0.02, 0.37])
def test_setpoints_from_the_knots_are_the_motion_sampled_exactly(arena_plan, turn_rate, dt):
    from covcli.trajectory import sample

    traj = trajectory(arena_plan, max_turn_rate=turn_rate, dt=0.02)
    assert traj.version == 2 and not traj.waits
    sampled = setpoints(traj, dt)
    assert sampled.version == 1 and sampled.params["dt"] == dt
    for r, pr in zip(sampled.robots, arena_plan.robots):
        reference = _plain_knots(arena_plan, pr, turn_rate)
        n = int(math.ceil(reference[-1, 0] / dt - 1e-9)) + 1
        times = np.arange(n) * dt
        want = sample(reference, times)
        assert r.setpoints == n
        assert np.allclose(r.t, times, atol=1e-6)
        assert np.abs(np.array(r.x) - want[:, 0]).max() <= 2e-6
        assert np.abs(np.array(r.y) - want[:, 1]).max() <= 2e-6
        turned = (np.array(r.heading) - want[:, 2] + 180.0) % 360.0 - 180.0
        assert np.abs(turned).max() <= 2e-4


def test_knots_grow_with_turns_not_with_mission_seconds(arena_plan):
    base = trajectory(arena_plan, dt=0.02)
    assert [r.knots for r in trajectory(arena_plan, dt=0.5).robots] == [r.knots for r in base.robots]
    slow = trajectory(arena_plan, speed=0.01)
    assert slow.makespan == pytest.approx(10 * base.makespan, rel=1e-6)
    assert [r.knots for r in slow.robots] == [r.knots for r in base.robots]
    for r, pr in zip(base.robots, arena_plan.robots):
        pts = waypoint_positions(arena_plan, pr)
        d = np.diff(pts, axis=0)
        turns = int(np.count_nonzero(np.abs(np.diff(np.arctan2(d[:, 1], d[:, 0]))) > 1e-9))
        # a straight run is two knots; a sharp corner without turning time adds two at one instant
        assert r.knots <= 2 * (turns + 2)
        assert r.knots < len(_plain_knots(arena_plan, pr))  # the straight runs' inner knots are gone


def _naive_compressed_equal(original: np.ndarray, compressed: np.ndarray, times: np.ndarray) -> bool:
    from covcli.trajectory import sample

    return bool(np.abs(sample(original, times) - sample(compressed, times)).max() <= 1e-7)


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.sampled_from(
                [0.0, 0.0, 0.5, 1.0, 2.5]
            ),  # time steps, repeats (instantaneous changes) included
            st.integers(-3, 3),
            st.integers(-3, 3),
            st.sampled_from([0.0, 0.0, 90.0, -45.0]),
            st.integers(0, 3),  # extra knots inserted on the straight line to the next one
        ),
        min_size=1,
        max_size=25,
    )
)
def test_compress_knots_keeps_the_interpolation(rows):
    from covcli.trajectory import compress_knots

    base, t, h = [], 0.0, 0.0
    for step, x, y, turn, _ in rows:
        t += step
        h += turn
        base.append((t, float(x), float(y), h))
    base = np.array(base)
    # insert collinear knots (and exact repeats) that carry no information
    full = [base[0]]
    for (_, _, _, _, extra), a, b in zip(rows[1:], base[:-1], base[1:]):
        for f in np.linspace(0, 1, extra + 2)[1:-1]:
            if b[0] > a[0]:
                full.append(a + f * (b - a))
        if extra == 3:
            full.append(full[-1].copy())  # a repeat
        full.append(b)
    full = np.array(full)
    out = compress_knots(full)
    times = np.unique(np.concatenate([full[:, 0], np.linspace(-1, full[-1, 0] + 1, 97)]))
    assert _naive_compressed_equal(full, out, times)
    # just after every instant too: a change of heading at one instant applies from then on
    assert _naive_compressed_equal(full, out, times + 1e-9)
    assert (
        len(out) <= len(base)
        and out[0].tolist() == full[0].tolist()
        and out[-1].tolist() == full[-1].tolist()
    )
    assert all(any(np.array_equal(row, f) for f in full) for row in out)  # only original knots kept


def test_version_1_trajectories_still_read_and_drive_everything(tmp_path, arena_plan, run_cli):
    from covcli.artefacts import parse_artefact, save_artefact, to_text
    from covcli.diff import diff_artefacts

    traj = trajectory(arena_plan, max_turn_rate=90.0)
    old = parse_artefact(to_text(setpoints(traj)), "old.json")
    assert old.version == 1 and [len(k) for k in old.robot_knots()] == [r.setpoints for r in old.robots]
    lines, data = diff_artefacts(traj, old)
    assert "trajectories_changed" not in data, lines  # the same motion in both forms
    moved = old.model_copy(deep=True)
    moved.robots[1].x[50] += 0.01
    assert "trajectories_changed" in diff_artefacts(traj, moved)[1]
    write_mcap(tmp_path / "old.mcap", arena_plan, old, {})
    save_artefact(old, tmp_path / "old.json")
    report = run_cli("report", tmp_path / "old.json", "--json")
    assert report.exit_code == 0 and json.loads(report.stdout)["setpoints"] == sum(
        r.setpoints for r in old.robots
    )


def test_mcap_poses_follow_the_knots_at_the_rate(tmp_path, arena_plan):
    from mcap.reader import make_reader

    from covcli.trajectory import sample

    traj = trajectory(arena_plan, max_turn_rate=90.0)
    write_mcap(tmp_path / "t.mcap", arena_plan, traj, {}, rate=4.0)
    knots = traj.robot_knots()
    seen = {r.index: [] for r in traj.robots}
    with open(tmp_path / "t.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(
            topics=[f"/robot_{r.index}/pose" for r in traj.robots]
        ):
            data = json.loads(message.data)
            seen[int(channel.topic.split("_")[1].split("/")[0])].append(
                (message.log_time / 1e9, data["pose"]["position"]["x"], data["pose"]["position"]["y"],
                 data["pose"]["orientation"]["z"], data["pose"]["orientation"]["w"])
            )  # fmt: skip
    for i, rows in seen.items():
        rows = np.array(rows)
        k = knots[i]
        assert set(np.round(k[:, 0], 6)) <= set(np.round(rows[:, 0], 6))  # every knot
        gaps = np.diff(rows[:, 0])
        assert gaps.max() <= 0.25 + 1e-9 and rows[-1, 0] == pytest.approx(k[-1, 0], abs=1e-6)
        want = sample(k, rows[:, 0])
        assert np.abs(rows[:, 1:3] - want[:, :2]).max() < 1e-9
        yaw = 2 * np.arctan2(rows[:, 3], rows[:, 4])
        assert np.abs((np.degrees(yaw) - want[:, 2] + 180) % 360 - 180).max() < 1e-6


def test_long_missions_get_a_lower_rate_and_a_warning(arena_plan):
    from covcli.mcap_io import MAX_RATE_POSES, effective_rate
    from covcli.trajectory import long_mission_warning

    traj = trajectory(arena_plan)
    assert effective_rate(traj, 10.0) == 10.0 and long_mission_warning(traj) is None
    slow = trajectory(arena_plan, speed=1e-4)  # about 4 days
    seconds = sum(r.mission_time for r in slow.robots)
    assert effective_rate(slow, 10.0) == pytest.approx(MAX_RATE_POSES / seconds)
    assert "check the map's scale" in long_mission_warning(slow)
    with pytest.raises(CovcliError, match="rate must be a positive number"):
        effective_rate(traj, 0.0)


def test_foxglove_layout_names_the_topics_of_the_mcap_file(tmp_path, run_cli):
    from covcli.mcap_io import read_summary

    out = tmp_path / "run"
    assert run_cli("run", ARENA, "-o", out, "--start-set", "good", "--cell-size", "0.5", "--no-pictures",
                   "--no-cache", "-q").exit_code == 0  # fmt: skip
    layout = json.loads((out / "foxglove-layout.json").read_text())
    panel = layout["configById"][layout["layout"]["first"]]
    assert panel["followTf"] == "map"
    topics = read_summary(out / "trajectory.mcap")["topics"]
    assert set(panel["topics"]) <= set(topics)
    assert {"/map", "/regions", "/paths"} <= set(panel["topics"])
    assert all(panel["topics"][t]["colorMode"] == "rgba-fields" for t in ("/map", "/regions"))
    assert all(panel["topics"][t]["visible"] for t in panel["topics"])
    plot = layout["configById"][layout["layout"]["second"]]
    for p in plot["paths"]:
        assert p["value"].split(".")[0] in topics
    # the trajectory command writes the same layout
    res = run_cli(
        "trajectory",
        out / "plan.json",
        "-o",
        tmp_path / "t.json",
        "--foxglove-layout",
        tmp_path / "l.json",
        "-q",
    )
    assert res.exit_code == 0 and json.loads((tmp_path / "l.json").read_text()) == layout
