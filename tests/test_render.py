"""Pictures people read without asking: legend, markers, scale bar, units, vector cells, cropping."""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from covcli.divide import divide
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.plan import plan
from covcli.render import ROBOT_COLOURS, _hex, _nice_length, _page_bounds, _tint, render_file

from .conftest import ARENA


@pytest.fixture(scope="module")
def arena_plan():
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    return plan(divide(mm, mm.start_sets["good"]))


def _svg(path):
    root = ET.parse(path).getroot()
    texts = [el.text or "" for el in root.iter() if el.tag.endswith("text")]
    return root, texts


def _area(d: str) -> float:
    """Area of a path made of 'Mx yhWvHh-Wz' rectangles."""
    total = 0.0
    for w, h in re.findall(r"h(-?[\d.]+)v(-?[\d.]+)h", d):
        total += abs(float(w) * float(h))
    return total


def test_svg_cells_are_vector_rectangles_with_a_legend(arena_plan, tmp_path):
    path = tmp_path / "plan.svg"
    render_file(arena_plan, str(path), longest_side=800)
    root, texts = _svg(path)
    assert not [el for el in root.iter() if el.tag.endswith("image")]  # no embedded bitmap
    paths = {
        el.get("fill"): el.get("d")
        for el in root.iter()
        if el.tag.endswith("path") and el.get("fill") != "none"
    }
    width = float(root.get("width"))
    scale = (800 - 20) / 6.0  # the arena is 6 m wide: pixels per metre
    a = np.array(arena_plan.assignment)
    for r in arena_plan.robots:
        colour = _hex(_tint(ROBOT_COLOURS[r.index]))
        cells = int(np.count_nonzero(a == r.index))
        assert _area(paths[colour]) == pytest.approx(cells * (0.5 * scale) ** 2, rel=1e-3)
        assert f"robot {r.index}: {r.region_cells} cells" in texts
    assert width == pytest.approx(800, abs=1)
    assert (
        any(t.startswith("revisit") for t in texts)
        and "end" in texts
        and any(t.startswith("start") for t in texts)
    )
    assert f"{_nice_length(6.0):g} m" in texts  # the scale bar
    title = texts[0]
    assert "longest path" in title and " m (" in title  # figures with their units


def test_movemap_title_and_legend(tmp_path):
    mm = movement_map(load_map(ARENA), cell_size=0.5)
    path = tmp_path / "mm.svg"
    render_file(mm, str(path), start_set="good", longest_side=600)
    _, texts = _svg(path)
    assert "cells of 0.5 m" in texts[0] and "robot radius" in texts[0]
    assert {"free cell", "blocked cell", "obstacle"} <= set(texts)


@pytest.mark.parametrize("length, want", [(6.0, 1.0), (30.0, 5.0), (0.9, 0.1), (120.0, 20.0)])
def test_scale_bar_lengths_are_round(length, want):
    assert _nice_length(length) == pytest.approx(want)


def test_ros_maps_are_cropped_to_their_free_space(tmp_path):
    from PIL import Image

    grey = np.full((200, 300), 205, dtype=np.uint8)  # unknown everywhere ...
    grey[80:120, 100:160] = 254  # ... but a room of 60 x 40 pixels
    Image.fromarray(grey).save(tmp_path / "m.png")
    (tmp_path / "m.yaml").write_text("image: m.png\nresolution: 0.05\norigin: [-5, -5, 0]\nnegate: 0\n"
                                     "occupied_thresh: 0.65\nfree_thresh: 0.196\n")  # fmt: skip
    mm = movement_map(load_map(tmp_path / "m.yaml"), cell_size=0.2, robot_radius=0.1)
    x0, y0, x1, y1 = _page_bounds(mm)
    assert x1 - x0 <= 3.0 + 4 * 0.2 + 1e-9 and y1 - y0 <= 2.0 + 4 * 0.2 + 1e-9  # the room and 2 cells around
    assert x0 >= 0.0 - 5 - 1e-9 and (x1 - x0) < 15 / 2
    path = tmp_path / "mm.png"
    render_file(mm, str(path), longest_side=500)
    with Image.open(path) as img:
        assert max(img.size) == 500 and img.size[0] > img.size[1]  # the room's shape, not the map's
