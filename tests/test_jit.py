"""covcli._jit: kernels give the same results interpreted and compiled, whole stages included, and
a small command never imports numba."""

from __future__ import annotations

import functools
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from covcli import _jit
from covcli.artefacts import to_text
from covcli.divide import divide
from covcli.divide.darp import DarpParams
from covcli.plan import plan

from .conftest import ARENA
from .test_divide import division_cases, raster_movemap


def _both(make):
    """``make()`` with every kernel interpreted, then with every kernel compiled."""
    with _jit.mode("interpreted"):
        slow = make()
    with _jit.mode("compiled"):
        fast = make()
    return slow, fast


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31), st.integers(3, 24), st.integers(3, 24), st.floats(0.0, 0.35))
def test_raster_movement_map_is_the_same_both_ways(seed, ny, nx, density):
    slow, fast = _both(lambda: raster_movemap(seed, ny, nx, density))
    assert to_text(slow) == to_text(fast)


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases(), st.sampled_from(["greedy", "improved"]))
def test_division_and_plan_are_the_same_both_ways(few_kicks, case, planner):
    if case is None:
        return
    mm, poses, variant = case
    params = DarpParams(**variant, max_iter=60, second_run_iter=60, final_iter=60, patience=30)

    def run():
        try:
            division = divide(mm, poses, params=params)
        except Exception as exc:  # noqa: BLE001 - the same refusal both ways is also agreement
            return type(exc).__name__, str(exc)
        return to_text(division), to_text(plan(division, planner=planner, jobs=1))

    slow, fast = _both(run)
    assert slow == fast


def _improved_plans_both_ways(case, **limits):
    """(interpreted, compiled) improved plans of a generated division with the improvement's
    size limits set to ``limits`` (None when the case gives no division)."""
    from covcli.plan import improve

    if case is None:
        return None
    mm, poses, variant = case
    params = DarpParams(**variant, max_iter=60, second_run_iter=60, final_iter=60, patience=30)
    try:
        division = divide(mm, poses, params=params)
    except Exception:  # noqa: BLE001 - refusals are the division test's business
        return None
    saved = {name: getattr(improve, name) for name in limits}
    for name, value in limits.items():
        setattr(improve, name, value)
    try:
        return _both(lambda: to_text(plan(division, planner="improved", jobs=1)))
    finally:
        for name, value in saved.items():
            setattr(improve, name, value)


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_plans_of_large_regions_are_the_same_both_ways(few_kicks, case):
    """The improvement of regions above MAX_CELLS (distances on demand, rounds), with a small
    limit so that every generated region is one."""
    both = _improved_plans_both_ways(case, MAX_CELLS=4)
    assert both is None or both[0] == both[1]


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(division_cases())
def test_plans_of_regions_in_one_round_are_the_same_both_ways(few_kicks, case):
    """The improvement of regions above ONE_ROUND_CELLS (distances on demand, a single round),
    with small limits so that every generated region is one."""
    both = _improved_plans_both_ways(case, MAX_CELLS=4, ONE_ROUND_CELLS=4)
    assert both is None or both[0] == both[1]


@pytest.fixture(scope="module")
def few_kicks():
    """Few kicks of the improvement, so that interpreted planning stays quick in this test."""
    from covcli.plan import improve

    saved = improve.improve_paths
    improve.improve_paths = functools.partial(saved, kicks=5)
    yield
    improve.improve_paths = saved


def test_a_switch_in_the_middle_changes_nothing(monkeypatch):
    """auto mode turns compiled part-way through a division (it announces nothing here, and its
    budget is half of what it counts): the same division as compiled throughout."""
    import covcli.divide as divide_stage

    mm = raster_movemap(7, 20, 20, 0.15)
    free = np.argwhere(np.array(mm.free, bool))
    poses = [(x + 0.5, y + 0.5, 0.0) for y, x in free[[0, len(free) // 2, -1]]]
    with _jit.mode("compiled"):
        fast = to_text(divide(mm, poses, ignore_unreachable=True))
    monkeypatch.setattr(divide_stage, "expected_work", lambda cells, robots: 0)
    monkeypatch.setattr(_jit, "WORK_BUDGET", 10**12)
    with _jit.mode("auto"):
        divide(mm, poses, ignore_unreachable=True)
        total = _jit._state.work
    monkeypatch.setattr(_jit, "WORK_BUDGET", total // 2)
    with _jit.mode("auto"):
        mixed = to_text(divide(mm, poses, ignore_unreachable=True))
        switched = _jit.compiled()
    assert switched and mixed == fast


def test_small_commands_do_not_import_numba(tmp_path):
    """The point of it all: movemap, divide and greedy plan of the arena at 0.5 m run without
    numba (about 0.4 s of a process), and a large computation still gets it."""
    script = f"""
import sys
from covcli.maps import load_map
from covcli.movemap import movement_map
from covcli.divide import divide
from covcli.plan import plan
mm = movement_map(load_map({str(ARENA)!r}), 0.5, 0.1)
division = divide(mm, mm.start_sets["good"])
plan(division, planner="greedy")
small = "numba" in sys.modules
plan(division, planner="improved")
print(small, "numba" in sys.modules)
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=True,
                         env={"PATH": "/usr/bin:/bin", "COVCLI_JIT": "auto"})  # fmt: skip
    assert out.stdout.split() == ["False", "True"], out.stderr


def test_expect_and_modes():
    with _jit.mode("auto"):
        assert not _jit.compiled()
        _jit.expect(_jit.WORK_BUDGET // 2)
        assert not _jit.compiled()
        _jit.expect(_jit.WORK_BUDGET + 1)
        assert _jit.compiled()
    with _jit.mode("interpreted"):
        _jit.expect(10**12)
        assert not _jit.compiled()
    with pytest.raises(ValueError, match="mode must be"):
        _jit.mode("fast")


def test_kernels_marked_inline_are_inlined_into_compiled_callers():
    """numba inlines a callee marked inline="always" only if the global it calls has
    `targetoptions` (covcli's Kernel wrapper lacked it, and every such kernel stayed a call): in
    the compiled _cost the distance lookup _d is inlined, no call to it is left."""
    import io
    import re

    from covcli.plan import improve

    assert improve._d.targetoptions == {"inline": "always"} and improve._cost.targetoptions == {}
    with _jit.mode("compiled"):
        improve._cost(np.arange(3, dtype=np.int64), np.zeros((3, 3), np.float32), *improve._dense_oracle(),
                      np.zeros((3, 2)), np.array([1.0, 0.0]), 0.0)  # fmt: skip
        text = io.StringIO()
        improve._cost.compiled.inspect_types(file=text)
    lines = text.getvalue().splitlines()
    loads = [m.group(1) for line in lines if (m := re.search(r"(\$\S+) = global\(_d:", line))]
    assert loads, "the typed code no longer names _d: the check below would pass for nothing"
    assert not [line for line in lines for var in loads if f"call {var}(" in line]
