"""Shared test helpers: paths, and running the CLI in-process with its exit code and output."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PROJECT_MAPS = ROOT / "maps"
SHARED_MAPS = ROOT.parent / "shared" / "maps"
ARENA = PROJECT_MAPS / "jetbot-arena.yaml"


@pytest.fixture
def shared_maps() -> Path:
    """The third-party maps beside the checkout; tests using them skip on a plain clone."""
    if not SHARED_MAPS.is_dir():
        pytest.skip("../shared/maps is not present (third-party maps are not shipped with covcli)")
    return SHARED_MAPS


@dataclass
class CliResult:
    exit_code: int
    stdout: str
    stderr: str


@pytest.fixture
def run_cli(capsys):
    """Run ``covcli ARGS...`` in this process through the real entry point (covcli.cli.main)."""
    from covcli.cli import main

    def run(*args: str) -> CliResult:
        capsys.readouterr()
        try:
            main([str(a) for a in args])
            code = 0
        except SystemExit as exc:
            code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
        out = capsys.readouterr()
        return CliResult(code, out.out, out.err)

    return run
