"""covcli warmup: after it, the README's quick start compiles nothing."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from covcli.cli import app
from covcli.warmup import compile_kernels

# The README's quick start in a fresh process, then every kernel it called: its compiled
# signatures that numba found in its cache and those it had to compile.
_QUICK_START = """
import json, sys
from covcli import _jit, pipeline
from covcli.maps import bundled_maps

arena = next(p for p in bundled_maps() if p.stem == "jetbot-arena")
pipeline.run(arena, sys.argv[1], start_set="good", cache_dir=None, pictures=False)
hits, misses = [], []
for name, module in list(sys.modules.items()):
    if not name.startswith("covcli"):
        continue
    for value in vars(module).values():
        if isinstance(value, _jit.Kernel) and value._compiled is not None:
            stats = value._compiled.stats
            hits += [value.__qualname__] * sum(stats.cache_hits.values())
            misses += [value.__qualname__] * sum(stats.cache_misses.values())
print(json.dumps({"compiled": _jit.compiled(), "hits": hits, "misses": misses}))
"""


def _quick_start(tmp_path, **env) -> dict:
    out = subprocess.run(
        [sys.executable, "-c", _QUICK_START, str(tmp_path / "out")],
        capture_output=True,
        text=True,
        check=True,
        env={**os.environ, "COVCLI_CACHE": str(tmp_path / "cache"), "COVCLI_JIT": "auto", **env},
    )
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["compiled"] and got["hits"] + got["misses"], "the quick start's plan runs compiled kernels"
    return got


def test_after_warmup_the_quick_start_loads_every_kernel_from_the_cache(tmp_path):
    lines = []
    compile_kernels(lines.append, jobs=1)
    assert [line.split(":")[0] for line in lines][:3] == [
        "movemap (a raster map)",
        "divide",
        "divide (the report's update)",
    ]
    assert any(line.startswith("plan (large regions)") for line in lines)
    got = _quick_start(tmp_path)
    assert got["misses"] == [], f"compiled during the run, not by the warm-up: {got['misses']}"


@pytest.mark.slow
def test_from_an_empty_numba_cache_the_warmup_covers_the_quick_start(tmp_path):
    """With numba's cache in empty folders (NUMBA_CACHE_DIR): without the warm-up the quick start
    compiles kernels; after `covcli warmup` it compiles none."""
    cold = _quick_start(tmp_path / "cold", NUMBA_CACHE_DIR=str(tmp_path / "numba-cold"))
    assert cold["misses"]
    warm = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba-warm")}
    subprocess.run([sys.executable, "-m", "covcli", "warmup", "-q"], check=True, env=warm)
    got = _quick_start(tmp_path / "warm", NUMBA_CACHE_DIR=warm["NUMBA_CACHE_DIR"])
    assert got["misses"] == [], f"compiled during the run, not by the warm-up: {got['misses']}"


def test_the_warmup_command_says_what_it_did():
    result = CliRunner().invoke(app, ["warmup"])
    assert result.exit_code == 0, result.output
    assert "plan (large regions)" in result.output and "compiled and cached" in result.output
    quiet = CliRunner().invoke(app, ["warmup", "-q"])
    assert quiet.exit_code == 0 and quiet.output == ""
