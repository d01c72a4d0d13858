"""The map readers: covcli's native YAML, ROS map_server YAML + image, Moving AI .map, and format detection."""

from __future__ import annotations

import hashlib
import math
import re
from pathlib import Path

import numpy as np
import pytest
import shapely
from PIL import Image

from covcli import CovcliError
from covcli.maps import load_map
from covcli.movemap import movement_map

from .conftest import ARENA, PROJECT_MAPS

BOUNDS = "bounds: {xmin: 0, ymin: 0, xmax: 10, ymax: 10}\n"


def write(tmp_path: Path, name: str, text: str | bytes) -> Path:
    path = tmp_path / name
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text)
    return path


def native(tmp_path: Path, text: str, name: str = "m.yaml"):
    return load_map(write(tmp_path, name, text))


# ====================================================================================== native YAML


def test_bounds_give_the_rectangle_and_no_boundary_polygon(tmp_path):
    m = native(tmp_path, "bounds: {xmin: -1, ymin: 2, xmax: 4, ymax: 7.5}\n")
    assert m.format == "covcli-yaml"
    assert m.bounds == (-1.0, 2.0, 4.0, 7.5)
    assert m.boundary is None
    assert m.polygons == []
    assert m.raster is None


def test_boundary_polygon_gives_its_bounds_and_shape(tmp_path):
    m = native(tmp_path, "boundary: [[0, 0], [8, 0], [8, 3], [4, 3], [4, 6], [0, 6]]\n")
    assert m.bounds == (0.0, 0.0, 8.0, 6.0)
    assert m.boundary is not None
    assert m.boundary.area == pytest.approx(8 * 3 + 4 * 3)
    assert m.boundary.equals(shapely.Polygon([(0, 0), (8, 0), (8, 3), (4, 3), (4, 6), (0, 6)]))


def test_name_defaults_to_the_file_stem_and_is_read_from_the_file(tmp_path):
    assert native(tmp_path, BOUNDS, name="my-lab.yaml").name == "my-lab"
    assert native(tmp_path, BOUNDS + "name: other\n", name="x.yaml").name == "other"


def test_wall_is_widened_by_half_width_and_extended_past_each_end(tmp_path):
    m = native(tmp_path, BOUNDS + "wall_width: 0.2\nwalls:\n  - [[1, 1], [4, 1]]\n")
    (wall,) = m.polygons
    assert wall.bounds == pytest.approx((0.9, 0.9, 4.1, 1.1))
    assert wall.area == pytest.approx((3 + 0.2) * 0.2)


def test_slanted_wall_area_is_length_plus_width_times_width(tmp_path):
    m = native(tmp_path, BOUNDS + "wall_width: 0.2\nwalls:\n  - [[1, 1], [4, 5]]\n")  # length 5
    (wall,) = m.polygons
    assert wall.area == pytest.approx((5 + 0.2) * 0.2)
    # the end points lie 0.1 inside the footprint's square ends, on its centre line
    assert wall.exterior.distance(shapely.Point(1, 1)) == pytest.approx(0.1)
    assert wall.exterior.distance(shapely.Point(4, 5)) == pytest.approx(0.1)


def test_per_wall_width_overrides_wall_width(tmp_path):
    m = native(
        tmp_path,
        BOUNDS
        + "wall_width: 0.05\nwalls:\n  - [[1, 1], [3, 1]]\n  - {points: [[1, 5], [3, 5]], width: 0.4}\n",
    )
    thin, thick = m.polygons
    assert thin.area == pytest.approx((2 + 0.05) * 0.05)
    assert thick.area == pytest.approx((2 + 0.4) * 0.4)
    assert thick.bounds == pytest.approx((0.8, 4.8, 3.2, 5.2))


def test_per_wall_width_works_without_wall_width(tmp_path):
    m = native(tmp_path, BOUNDS + "walls:\n  - {points: [[1, 1], [3, 1]], width: 0.1}\n")
    assert m.polygons[0].area == pytest.approx(2.1 * 0.1)


def test_polyline_wall_is_the_union_of_its_square_ended_segments(tmp_path):
    m = native(tmp_path, BOUNDS + "walls:\n  - {points: [[0, 0], [2, 0], [2, 2]], width: 0.2}\n")
    (wall,) = m.polygons
    assert wall.geom_type == "Polygon"
    expected = shapely.box(-0.1, -0.1, 2.1, 0.1).union(shapely.box(1.9, -0.1, 2.1, 2.1))
    assert wall.area == pytest.approx(0.84)
    assert wall.symmetric_difference(expected).area == pytest.approx(0, abs=1e-12)


def test_obstacle_forms(tmp_path):
    m = native(
        tmp_path,
        BOUNDS
        + "obstacles:\n"
        + "  - [[5, 1], [6, 1], [5.5, 2]]\n"
        + "  - {polygon: [[0, 4], [3, 4], [3, 7], [0, 7]], holes: [[[1, 5], [2, 5], [2, 6], [1, 6]]]}\n"
        + "  - {rectangle: [6, 3, 7, 4.5]}\n"
        + "  - {circle: [3, 1], radius: 0.3}\n",
    )
    triangle, holed, rect, circle = m.polygons
    assert triangle.area == pytest.approx(0.5)
    assert holed.area == pytest.approx(9 - 1)
    assert len(holed.interiors) == 1
    assert not holed.contains(shapely.Point(1.5, 5.5))
    assert holed.contains(shapely.Point(0.5, 4.5))
    assert rect.bounds == pytest.approx((6, 3, 7, 4.5))
    assert rect.area == pytest.approx(1.5)
    assert circle.area == pytest.approx(math.pi * 0.09, rel=1e-3)
    assert circle.bounds == pytest.approx((2.7, 0.7, 3.3, 1.3), abs=1e-9)


def test_polygon_without_holes_key(tmp_path):
    m = native(tmp_path, BOUNDS + "obstacles:\n  - {polygon: [[0, 0], [1, 0], [1, 1]]}\n")
    assert m.polygons[0].area == pytest.approx(0.5)
    assert len(m.polygons[0].interiors) == 0


def test_walls_come_before_obstacles_in_polygons(tmp_path):
    m = native(
        tmp_path,
        BOUNDS + "wall_width: 0.1\nwalls: [[[1, 1], [2, 1]]]\nobstacles: [{rectangle: [5, 5, 6, 6]}]\n",
    )
    assert len(m.polygons) == 2
    assert m.polygons[0].area == pytest.approx(1.1 * 0.1)
    assert m.polygons[1].area == pytest.approx(1.0)


def test_start_sets_are_float_triples(tmp_path):
    m = native(tmp_path, BOUNDS + "start_sets:\n  pair: [[1, 2, 90], [3.5, 4, -45]]\n  one: [[0, 0, 0]]\n")
    assert m.start_sets == {"pair": [(1.0, 2.0, 90.0), (3.5, 4.0, -45.0)], "one": [(0.0, 0.0, 0.0)]}
    for poses in m.start_sets.values():
        for pose in poses:
            assert isinstance(pose, tuple) and len(pose) == 3
            assert all(type(v) is float for v in pose)


def test_defaults_are_read_from_the_file(tmp_path):
    m = native(tmp_path, BOUNDS + "robot_radius: 0.15\ncell_size: 0.3\n")
    assert m.robot_radius == 0.15
    assert m.cell_size == 0.3
    bare = native(tmp_path, BOUNDS, name="bare.yaml")
    assert bare.robot_radius is None
    assert bare.cell_size is None
    assert native(tmp_path, BOUNDS + "robot_radius: 0\n", name="zero.yaml").robot_radius == 0.0


def test_boundary_is_wall_defaults_to_true(tmp_path):
    assert native(tmp_path, BOUNDS).boundary_is_wall is True
    assert native(tmp_path, BOUNDS + "boundary_is_wall: false\n", name="b.yaml").boundary_is_wall is False


def test_source_hash_is_sha256_of_the_file(tmp_path):
    path = write(tmp_path, "m.yaml", BOUNDS)
    assert load_map(path).source_hashes == {"map": hashlib.sha256(path.read_bytes()).hexdigest()}


@pytest.mark.parametrize("name", ["jetbot-arena.yaml", "open-room.yaml", "office.yaml", "maze.yaml"])
def test_shipped_maps_load(name):
    m = load_map(PROJECT_MAPS / name)
    assert m.format == "covcli-yaml"
    assert m.raster is None
    assert m.polygons, "every shipped map has obstacles"
    assert all(p.is_valid and p.area > 0 for p in m.polygons)
    assert m.robot_radius is not None and m.robot_radius > 0
    xmin, ymin, xmax, ymax = m.bounds
    assert xmax > xmin and ymax > ymin


def test_arena_matches_the_report():
    m = load_map(ARENA)
    assert m.name == "jetbot-arena"
    assert len(m.polygons) == 22
    assert m.bounds == (-3.0, -1.5, 3.0, 1.5)
    assert m.robot_radius == 0.1
    assert m.boundary is None
    assert m.boundary_is_wall is False
    assert len(m.start_sets) == 13
    assert m.start_sets["good"] == [(-2.1, -1.0, 90.0), (0.6, 0.2, -90.0), (2.6, -1.2, 180.0)]
    # 5 cm tape: every wall is about (length + 0.05) x 0.05
    for wall in m.polygons:
        xy = np.asarray(wall.minimum_rotated_rectangle.exterior.coords)
        short, long = sorted(np.hypot(*(xy[1:3] - xy[0:2]).T))
        assert short == pytest.approx(0.05, abs=1e-9)
        assert wall.area == pytest.approx(long * short)


def test_office_has_file_cell_size():
    m = load_map(PROJECT_MAPS / "office.yaml")
    assert (m.robot_radius, m.cell_size) == (0.15, 0.3)


def test_open_room_has_a_boundary_polygon():
    m = load_map(PROJECT_MAPS / "open-room.yaml")
    assert m.boundary is not None
    assert m.bounds == (0.0, 0.0, 8.0, 6.0)
    assert not m.boundary.covers(shapely.Point(6, 5))  # the notch of the L


# ------------------------------------------------------------------------------- native YAML errors


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            BOUNDS + "obstacles:\n  - [[0, 0], [2, 2], [2, 0], [0, 2]]\n",
            r"obstacles\[0\]: invalid polygon \(self-intersection",
        ),
        ("boundary: [[0, 0], [2, 2], [2, 0], [0, 2]]\n", r"boundary: invalid polygon \(self-intersection"),
        (BOUNDS + "obstacles:\n  - [[0, 0], [2, 2]]\n", r"obstacles\[0\]: expected a list of at least 3"),
        (
            BOUNDS + "obstacles:\n  - {polygon: [[0, 0], [2, 2]]}\n",
            r"obstacles\[0\]\.polygon: expected a list of at least 3",
        ),
        ("boundary: [[0, 0], [1, 1]]\n", r"boundary: expected a list of at least 3"),
        (BOUNDS + "obstacles:\n  - [[1, 1], [1, 1], [1, 1]]\n", r"obstacles\[0\]: polygon has zero area"),
        ("name: x\n", r"needs 'bounds' or 'boundary'"),
        (BOUNDS + "boundary: [[0, 0], [1, 0], [1, 1]]\n", r"either 'bounds' or 'boundary', not both"),
        ("bounds: {xmin: 2, ymin: 0, xmax: 2, ymax: 1}\n", r"need xmax > xmin"),
        ("bounds: {xmin: 3, ymin: 0, xmax: 2, ymax: 1}\n", r"need xmax > xmin"),
        ("bounds: {xmin: 0, ymin: 1, xmax: 2, ymax: 0}\n", r"ymax > ymin"),
        ("bounds: {xmin: 0, ymin: 0, xmax: 1}\n", r"bounds: expected \{xmin, ymin, xmax, ymax\}"),
        ("bounds: [0, 0, 1, 1]\n", r"bounds: expected"),
        (BOUNDS + "colour: red\n", r"unknown keys \['colour'\]"),
        (BOUNDS + "walls:\n  - [[1, 1], [2, 1]]\n", r"walls\[0\]: wall has no width"),
        (
            BOUNDS + "walls:\n  - {points: [[1, 1], [2, 1]], width: 0}\n",
            r"walls\[0\]: wall width must be > 0",
        ),
        (
            BOUNDS + "walls:\n  - {points: [[1, 1], [2, 1]], width: -0.1}\n",
            r"walls\[0\]: wall width must be > 0",
        ),
        (BOUNDS + "wall_width: 0\n", r"wall_width must be > 0"),
        (BOUNDS + "wall_width: 0.1\nwalls:\n  - [[1, 1], [1, 1]]\n", r"walls\[0\]: wall has zero length"),
        (
            BOUNDS + "walls:\n  - {points: [[1, 1], [2, 1]], thickness: 1}\n",
            r"unknown wall keys \['thickness'\]",
        ),
        (
            BOUNDS + "obstacles:\n  - [[0, 0], [abc, 0], [0, 1]]\n",
            r"obstacles\[0\]\[1\]: expected a finite number, got 'abc'",
        ),
        (BOUNDS + "obstacles:\n  - [[0, 0], [.nan, 0], [0, 1]]\n", r"expected a finite number, got nan"),
        (BOUNDS + "obstacles:\n  - [[0, 0], [true, 0], [0, 1]]\n", r"expected a finite number, got True"),
        ("bounds: {xmin: 0, ymin: 0, xmax: .inf, ymax: 1}\n", r"bounds\.xmax: expected a finite number"),
        (
            "bounds: {xmin: 0, ymin: 0, xmax: '5', ymax: 1}\n",
            r"bounds\.xmax: expected a finite number, got '5'",
        ),
        (
            BOUNDS + "start_sets:\n  far: [[1, 1, 0], [11, 5, 90]]\n",
            r"start_sets\.far\[1\]: pose \(11, 5\) lies outside the map",
        ),
        (
            "boundary: [[0, 0], [8, 0], [8, 3], [4, 3], [4, 6], [0, 6]]\nstart_sets:\n  notch: [[6, 5, 0]]\n",
            r"start_sets\.notch\[0\]: pose \(6, 5\) lies outside",
        ),
        (BOUNDS + "start_sets:\n  a: [[1, 1]]\n", r"start_sets\.a\[0\]: expected \[x, y, h\]"),
        (BOUNDS + "start_sets:\n  a: []\n", r"start_sets\.a: expected a non-empty list"),
        (BOUNDS + "start_sets: [[1, 1, 0]]\n", r"start_sets: expected a mapping"),
        (BOUNDS + "robot_radius: -0.1\n", r"robot_radius: must be >= 0, got -0\.1"),
        (BOUNDS + "cell_size: 0\n", r"cell_size: must be > 0, got 0"),
        (BOUNDS + "cell_size: -1\n", r"cell_size: must be > 0"),
        (BOUNDS + "boundary_is_wall: 1\n", r"boundary_is_wall must be true or false"),
        ("covcli_map: 2\n" + BOUNDS, r"covcli_map format 2 is not supported"),
        (
            BOUNDS + "obstacles:\n  - {rectangle: [1, 1, 0, 2]}\n",
            r"rectangle must be \[xmin, ymin, xmax, ymax\]",
        ),
        (BOUNDS + "obstacles:\n  - {circle: [1, 1], radius: 0}\n", r"circle radius must be > 0"),
        (BOUNDS + "obstacles:\n  - {circle: [1, 1]}\n", r"unknown obstacle keys \['circle'\]"),
        (BOUNDS + "obstacles:\n  - 5\n", r"obstacles\[0\]: expected a polygon"),
        (BOUNDS + "obstacles: {a: 1}\n", r"obstacles: expected a list"),
        (
            BOUNDS
            + "obstacles:\n  - {polygon: [[0, 0], [5, 0], [5, 5], [0, 5]], holes: [[[6, 6], [7, 6], [7, 7]]]}\n",
            r"invalid polygon \(hole lies outside shell",
        ),
    ],
    ids=lambda v: v if len(v) < 40 else None,
)
def test_native_errors(tmp_path, text, match):
    with pytest.raises(CovcliError, match=match) as info:
        native(tmp_path, text)
    assert str(tmp_path / "m.yaml") in str(info.value)  # every message names the file


def test_zero_area_polygon_is_rejected(tmp_path):
    with pytest.raises(CovcliError, match=r"obstacles\[0\]: (invalid polygon|polygon has zero area)"):
        native(tmp_path, BOUNDS + "obstacles:\n  - [[0, 0], [1, 0], [2, 0]]\n")


def test_zero_area_polygon_says_zero_area(tmp_path):
    with pytest.raises(CovcliError, match="zero area"):
        native(tmp_path, BOUNDS + "obstacles:\n  - [[0, 0], [1, 0], [2, 0]]\n")


def test_holes_that_are_not_a_list(tmp_path):
    with pytest.raises(CovcliError, match="holes"):
        native(tmp_path, BOUNDS + "obstacles:\n  - {polygon: [[0, 0], [5, 0], [5, 5], [0, 5]], holes: 5}\n")


def test_integer_too_large_for_a_float(tmp_path):
    with pytest.raises(CovcliError, match=r"bounds\.xmax"):
        native(tmp_path, "bounds: {xmin: 0, ymin: 0, xmax: " + "9" * 400 + ", ymax: 1}\n")


def test_malformed_yaml(tmp_path):
    with pytest.raises(CovcliError, match=r"malformed YAML at line \d+ column \d+"):
        native(tmp_path, "bounds: {xmin: 0, ymin: 0\nwalls: [[[1, 1]\n")


def test_yaml_tab_indentation_is_malformed(tmp_path):
    with pytest.raises(CovcliError, match="malformed YAML"):
        native(tmp_path, "bounds:\n\t- 1\n")


@pytest.mark.parametrize("text", ["- 1\n- 2\n", "just a string\n", ""])
def test_yaml_that_is_not_a_mapping(tmp_path, text):
    with pytest.raises(CovcliError, match="expected a YAML mapping"):
        native(tmp_path, text)


def test_yaml_that_is_not_text(tmp_path):
    with pytest.raises(CovcliError, match="not a text file"):
        load_map(write(tmp_path, "m.yaml", b"\xff\xfe\x00\x81"))


# ====================================================================================== ROS map_server

ROS_YAML = "image: {image}\nresolution: 0.5\norigin: [1.0, 2.0, 0.0]\nnegate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
# a 3 x 2 image, first row the top: free, occupied, unknown-just-above-free / free, unknown, white
PIXELS = np.array([[254, 0, 205], [206, 100, 255]], dtype=np.uint8)


def expected_blocked(pixels: np.ndarray, maxval: int = 255, negate: bool = False, free_thresh: float = 0.196):
    p = pixels / maxval if negate else (maxval - pixels.astype(np.float64)) / maxval
    return ~(p < free_thresh)[::-1]


def pgm_p5(pixels: np.ndarray, maxval: int = 255, comment: bool = False) -> bytes:
    h, w = pixels.shape
    header = b"P5\n" + (b"# CREATOR: test\n" if comment else b"") + f"{w} {h}\n{maxval}\n".encode()
    data = pixels.astype(">u2" if maxval > 255 else "u1").tobytes()
    return header + data


def ros(tmp_path: Path, image_name: str, image: bytes | Image.Image, negate: int = 0, extra: str = ""):
    img_path = tmp_path / image_name
    img_path.parent.mkdir(parents=True, exist_ok=True)
    if isinstance(image, bytes):
        img_path.write_bytes(image)
    else:
        image.save(img_path)
    yaml_path = write(tmp_path, "map.yaml", ROS_YAML.format(image=image_name, negate=negate) + extra)
    return yaml_path


def test_ros_binary_pgm(tmp_path):
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS)))
    assert m.format == "ros"
    assert m.name == "map"
    assert m.polygons == []
    assert m.raster.blocked.dtype == bool
    assert m.raster.blocked.shape == (2, 3)
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))
    # spelled out: bottom map row is the image's last row [206 free, 100 unknown, 255 free]
    assert m.raster.blocked.tolist() == [[False, True, False], [False, True, True]]


def test_ros_thresholds_occupied_and_unknown_are_blocked(tmp_path):
    # p = (255 - v) / 255: 206 -> 0.1922 free, 205 -> 0.1961 unknown, 128 -> 0.498 unknown, 50 -> 0.80 occupied
    values = np.array([[206, 205, 128, 50, 0, 255]], dtype=np.uint8)
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(values)))
    assert m.raster.blocked.tolist() == [[False, True, True, True, True, False]]


def test_ros_free_thresh_is_read(tmp_path):
    values = np.array([[200, 150, 100]], dtype=np.uint8)  # p = 0.216, 0.412, 0.608
    path = ros(tmp_path, "m.pgm", pgm_p5(values))
    path.write_text(path.read_text().replace("free_thresh: 0.196", "free_thresh: 0.5"))
    assert load_map(path).raster.blocked.tolist() == [[False, False, True]]


def test_ros_ascii_pgm_with_comment(tmp_path):
    text = b"P2\n# CREATOR: hand\n3 2\n255\n254 0 205\n206 100 255\n"
    m = load_map(ros(tmp_path, "m.pgm", text))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_binary_pgm_with_comment(tmp_path):
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS, comment=True)))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_png(tmp_path):
    m = load_map(ros(tmp_path, "m.png", Image.fromarray(PIXELS, "L")))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_rgb_png_averages_the_channels(tmp_path):
    m = load_map(ros(tmp_path, "m.png", Image.fromarray(PIXELS, "L").convert("RGB")))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_16_bit_pgm(tmp_path):
    pixels16 = PIXELS.astype(np.uint16) * 257  # the same shades at maxval 65535
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(pixels16, maxval=65535)))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(pixels16, maxval=65535))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_16_bit_png(tmp_path):
    pixels16 = np.array([[10000, 65535, 52685]], dtype=np.uint16)  # occupied, free, unknown
    m = load_map(ros(tmp_path, "m.png", Image.fromarray(pixels16)))
    assert m.raster.blocked.tolist() == [[True, False, True]]


def test_ros_negate_inverts(tmp_path):
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS), negate=1))
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS, negate=True))
    # p = v / 255: only 0 is free
    assert m.raster.blocked.tolist() == [[True, True, True], [True, False, True]]


def test_ros_first_image_row_is_the_top(tmp_path):
    top_free_bottom_wall = np.array(
        [[254, 254, 254, 254], [254, 254, 254, 254], [0, 0, 0, 0]], dtype=np.uint8
    )
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(top_free_bottom_wall)))
    assert m.raster.blocked[0].all()  # row 0 is at ymin: the image's last row
    assert not m.raster.blocked[1:].any()


def test_ros_bounds_and_raster_geometry(tmp_path):
    m = load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS)))
    assert m.raster.resolution == 0.5
    assert m.raster.origin == (1.0, 2.0)
    assert m.bounds == (1.0, 2.0, 1.0 + 3 * 0.5, 2.0 + 2 * 0.5)
    assert m.raster.bounds == m.bounds
    assert m.boundary_is_wall is True
    assert m.robot_radius is None and m.cell_size is None


def test_ros_origin_without_yaw(tmp_path):
    path = ros(tmp_path, "m.pgm", pgm_p5(PIXELS))
    path.write_text(path.read_text().replace("[1.0, 2.0, 0.0]", "[-1, -2]"))
    assert load_map(path).bounds == (-1.0, -2.0, 0.5, -1.0)


def test_ros_robot_radius_is_read(tmp_path):
    assert load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS), extra="robot_radius: 0.2\n")).robot_radius == 0.2


def test_ros_source_hashes(tmp_path):
    image = pgm_p5(PIXELS)
    path = ros(tmp_path, "m.pgm", image)
    m = load_map(path)
    assert set(m.source_hashes) == {"map", "image"}
    assert m.source_hashes["map"] == hashlib.sha256(path.read_bytes()).hexdigest()
    assert m.source_hashes["image"] == hashlib.sha256(image).hexdigest()


def test_ros_image_path_is_relative_to_the_yaml(tmp_path, monkeypatch):
    sub = tmp_path / "maps"
    sub.mkdir()
    ros(sub, "img/m.pgm", pgm_p5(PIXELS))
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    monkeypatch.chdir(elsewhere)
    m = load_map(Path("..") / "maps" / "map.yaml")
    np.testing.assert_array_equal(m.raster.blocked, expected_blocked(PIXELS))


def test_ros_absolute_image_path(tmp_path):
    img = tmp_path / "elsewhere" / "m.pgm"
    img.parent.mkdir()
    img.write_bytes(pgm_p5(PIXELS))
    path = write(tmp_path, "map.yaml", ROS_YAML.format(image=img, negate=0))
    np.testing.assert_array_equal(load_map(path).raster.blocked, expected_blocked(PIXELS))


# ------------------------------------------------------------------------------------ ROS errors


def test_ros_truncated_binary_pgm(tmp_path):
    with pytest.raises(CovcliError, match=r"truncated PGM: 3x2 pixels need 6 bytes, file has 4"):
        load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS)[:-2]))


def test_ros_truncated_16_bit_pgm(tmp_path):
    with pytest.raises(CovcliError, match="truncated"):
        load_map(ros(tmp_path, "m.pgm", pgm_p5(PIXELS.astype(np.uint16) * 257, maxval=65535)[:-1]))


def test_ros_truncated_ascii_pgm(tmp_path):
    with pytest.raises(CovcliError, match="truncated"):
        load_map(ros(tmp_path, "m.pgm", b"P2\n3 2\n255\n254 0 205\n206\n"))


def test_ros_truncated_pgm_header(tmp_path):
    with pytest.raises(CovcliError, match="truncated PGM header"):
        load_map(ros(tmp_path, "m.pgm", b"P5\n3 "))


def test_ros_pgm_value_above_maxval(tmp_path):
    with pytest.raises(CovcliError, match="exceed maxval"):
        load_map(ros(tmp_path, "m.pgm", b"P2\n2 1\n100\n50 101\n"))


def test_ros_truncated_png(tmp_path):
    import io

    buf = io.BytesIO()
    noise = np.random.default_rng(0).integers(0, 256, (40, 40), dtype=np.uint8)  # does not compress away
    Image.fromarray(noise).save(buf, "PNG")
    blob = buf.getvalue()
    with pytest.raises(CovcliError, match="truncated"):
        load_map(ros(tmp_path, "m.png", blob[: len(blob) // 2]))


def test_ros_image_that_is_not_an_image(tmp_path):
    with pytest.raises(CovcliError, match="unreadable"):
        load_map(ros(tmp_path, "m.png", b"hello, not a picture"))


def test_ros_missing_image(tmp_path):
    path = write(tmp_path, "map.yaml", ROS_YAML.format(image="nowhere.pgm", negate=0))
    with pytest.raises(CovcliError, match=r"nowhere\.pgm: no such file"):
        load_map(path)


@pytest.mark.parametrize(
    ("old", "new", "match"),
    [
        ("[1.0, 2.0, 0.0]", "[1.0, 2.0, 0.5]", r"origin yaw 0\.5 is not supported"),
        ("[1.0, 2.0, 0.0]", "[1.0]", r"'origin' must be \[x, y, yaw\]"),
        ("[1.0, 2.0, 0.0]", "[1.0, x, 0]", r"'origin' must be a number"),
        ("resolution: 0.5", "resolution: 0", r"resolution must be > 0"),
        ("resolution: 0.5", "resolution: -0.05", r"resolution must be > 0"),
        ("resolution: 0.5\n", "", r"needs 'resolution'"),
        ("free_thresh: 0.196", "free_thresh: 0.7", r"free_thresh <= occupied_thresh"),
        ("occupied_thresh: 0.65", "occupied_thresh: 1.5", r"occupied_thresh <= 1"),
        ("negate: 0", "negate: 0\nmode: fancy", r"unknown mode 'fancy'"),
        ("negate: 0", "negate: 0\nrobot_radius: -1", r"robot_radius must be >= 0"),
        ("image: m.pgm", "image: ''", r"'image' must name"),
    ],
)
def test_ros_yaml_errors(tmp_path, old, new, match):
    path = ros(tmp_path, "m.pgm", pgm_p5(PIXELS))
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new))
    with pytest.raises(CovcliError, match=match):
        load_map(path)


@pytest.mark.parametrize("suffix", [".pgm", ".png"])
def test_image_given_directly_needs_the_yaml(tmp_path, suffix):
    if suffix == ".pgm":
        path = write(tmp_path, "m.pgm", pgm_p5(PIXELS))
    else:
        path = tmp_path / "m.png"
        Image.fromarray(PIXELS, "L").save(path)
    with pytest.raises(CovcliError, match=r"needs its ROS map_server YAML.*give the \.yaml file"):
        load_map(path)


# ====================================================================================== Moving AI

MAI = "type octile\nheight 3\nwidth 4\nmap\n.G@S\nOTW.\n..@@\n"


def test_movingai_terrain_and_flip(tmp_path):
    m = load_map(write(tmp_path, "m.map", MAI))
    assert m.format == "movingai"
    assert m.name == "m"
    # the file's last line is row 0 (y up)
    assert m.raster.blocked.tolist() == [
        [False, False, True, True],  # ..@@
        [True, True, True, False],  # OTW.
        [False, False, True, False],  # .G@S
    ]


@pytest.mark.parametrize(
    ("char", "blocked"),
    [(".", False), ("G", False), ("S", False), ("@", True), ("O", True), ("T", True), ("W", True)],
)
def test_movingai_each_terrain_character(tmp_path, char, blocked):
    m = load_map(write(tmp_path, "m.map", f"type octile\nheight 1\nwidth 3\nmap\n.{char}.\n"))
    assert m.raster.blocked.tolist() == [[False, blocked, False]]


def test_movingai_crlf_reads_like_lf(tmp_path):
    lf = load_map(write(tmp_path, "lf.map", MAI))
    crlf = load_map(write(tmp_path, "crlf.map", MAI.replace("\n", "\r\n").encode("ascii")))
    assert (tmp_path / "crlf.map").read_bytes().count(b"\r\n") == 7
    np.testing.assert_array_equal(lf.raster.blocked, crlf.raster.blocked)
    assert lf.bounds == crlf.bounds


def test_movingai_without_final_newline_and_with_trailing_blank_lines(tmp_path):
    ref = load_map(write(tmp_path, "a.map", MAI)).raster.blocked
    np.testing.assert_array_equal(load_map(write(tmp_path, "b.map", MAI.rstrip("\n"))).raster.blocked, ref)
    np.testing.assert_array_equal(load_map(write(tmp_path, "c.map", MAI + "\n\n")).raster.blocked, ref)


def test_movingai_geometry_and_defaults(tmp_path):
    m = load_map(write(tmp_path, "m.map", MAI))
    assert m.raster.resolution == 1.0
    assert m.raster.origin == (0.0, 0.0)
    assert m.raster.blocked.shape == (3, 4)
    assert m.bounds == (0.0, 0.0, 4.0, 3.0)
    assert m.robot_radius == 0.25
    assert m.cell_size == 1.0
    assert m.boundary_is_wall is True
    assert m.source_hashes == {"map": hashlib.sha256(MAI.encode()).hexdigest()}


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "type octile\nheight 3\nwidth 4\nmap\n....\n....\n",
            r"header says height 3 but the map has 2 lines",
        ),
        (
            "type octile\nheight 1\nwidth 4\nmap\n....\n....\n",
            r"header says height 1 but the map has 2 lines",
        ),
        (
            "type octile\nheight 2\nwidth 4\nmap\n....\n.....\n",
            r"map line 2 has 5 characters, header says width 4",
        ),
        ("type octile\nheight 2\nwidth 4\nmap\n...\n....\n", r"map line 1 has 3 characters"),
        ("type octile\nheight 2\nwidth 4\nmap\n....\n..X.\n", r"map line 2: unknown terrain character 'X'"),
        ("type octile\nheight 1\nwidth 4\nmap\n.. .\n", r"unknown terrain character ' '"),
        ("....\n....\n", r"not a Moving AI map \(unexpected header line 1"),
        ("type octile\nwidth 4\nmap\n....\n", r"needs 'type', 'height', 'width' and 'map'"),
        ("type octile\nheight 1\nwidth 4\n", r"needs 'type', 'height', 'width' and 'map'"),
        ("", r"not a Moving AI map"),
        ("type octile\nheight two\nwidth 4\nmap\n....\n", r"height and width must be integers"),
        ("type octile\nheight 0\nwidth 4\nmap\n", r"must be >= 1"),
        ("type octile\nheight 1\nwidth 1\nmap\n\u00e9\n", r"non-ASCII"),
    ],
)
def test_movingai_errors(tmp_path, text, match):
    with pytest.raises(CovcliError, match=match):
        load_map(write(tmp_path, "m.map", text.encode("utf-8")))


# ====================================================================================== detection


@pytest.mark.parametrize(
    ("name", "content", "ext"),
    [
        ("notes.txt", "random words, not a map\n", "'.txt'"),
        ("map.json", '{"bounds": [0, 0, 1, 1]}', "'.json'"),
        ("README", "hello\n", r"'\(no extension\)'"),
    ],
)
def test_unknown_format(tmp_path, name, content, ext):
    with pytest.raises(CovcliError, match=rf"unknown map format {ext}"):
        load_map(write(tmp_path, name, content))


def test_movingai_content_is_recognised_without_the_extension(tmp_path):
    m = load_map(write(tmp_path, "grid.txt", "type octile\nheight 1\nwidth 2\nmap\n.@\n"))
    assert m.format == "movingai"


def test_yml_extension_and_upper_case(tmp_path):
    assert load_map(write(tmp_path, "a.yml", BOUNDS)).format == "covcli-yaml"
    assert load_map(write(tmp_path, "B.YAML", BOUNDS)).format == "covcli-yaml"
    assert load_map(write(tmp_path, "C.MAP", MAI)).format == "movingai"


def test_missing_file(tmp_path):
    with pytest.raises(CovcliError, match=re.escape(f"{tmp_path / 'nope.yaml'}: no such file")):
        load_map(tmp_path / "nope.yaml")


def test_directory(tmp_path):
    folder = tmp_path / "folder.yaml"
    folder.mkdir()
    with pytest.raises(CovcliError, match="is a directory"):
        load_map(folder)


def test_load_map_accepts_str(tmp_path):
    assert load_map(str(write(tmp_path, "m.yaml", BOUNDS))).bounds == (0.0, 0.0, 10.0, 10.0)


# ====================================================================================== third-party maps


def movingai_header(path: Path) -> tuple[int, int]:
    header = {}
    for line in path.read_text().splitlines():
        if line.strip().lower() == "map":
            break
        key, _, value = line.strip().partition(" ")
        header[key.lower()] = int(value) if key.lower() in ("height", "width") else value
    return header["height"], header["width"]


def test_third_party_movingai_maps(shared_maps):
    files = sorted((shared_maps / "movingai").glob("*.map")) + sorted((shared_maps / "ls-mcpp").glob("*.map"))
    assert len(files) >= 2
    for path in files:
        m = load_map(path)
        assert m.format == "movingai", path
        assert m.raster.blocked.shape == movingai_header(path), path
        assert m.bounds == (0.0, 0.0, float(m.raster.width), float(m.raster.height)), path
        mm = movement_map(m)
        assert mm.counts.free_cells > 0, path
        assert mm.grid.nx == m.raster.width and mm.grid.ny == m.raster.height, path
        # a free cell is never on a blocked pixel (cell size 1 = one pixel per cell)
        assert not (np.array(mm.free, dtype=bool) & m.raster.blocked).any(), path


def test_third_party_ros_map(shared_maps):
    m = load_map(shared_maps / "ros" / "tb3_sandbox.yaml")
    assert m.format == "ros"
    assert m.raster.blocked.shape == (384, 384)
    assert m.raster.resolution == 0.05
    assert m.raster.origin == (-10.0, -10.0)
    assert m.bounds == pytest.approx((-10.0, -10.0, 9.2, 9.2))
    assert set(m.source_hashes) == {"map", "image"}
    assert m.raster.blocked.any() and not m.raster.blocked.all()
    mm = movement_map(m, robot_radius=0.1, cell_size=0.2)
    assert mm.counts.free_cells > 0
    assert mm.inputs == m.source_hashes
