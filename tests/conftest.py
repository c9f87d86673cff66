"""Shared fixtures: the built engine, the shipped measured data, fake engines for failure tests."""

from __future__ import annotations

import os
import stat
from pathlib import Path

import pytest

from sinterflow.paths import PROJECT_DIR

NECK_DATA = (PROJECT_DIR / "data" / "neck_growth").resolve()
EXP91D = NECK_DATA / "raw" / "PA12_virgin_R32.10um_exp91D.csv"


@pytest.fixture(scope="session")
def engine():
    """The LIGGGHTS engine with the sintering model; fails (not skips) when it has not been built."""
    from sinterflow.engine.profile import find_engine

    return find_engine()


@pytest.fixture
def fake_engine(tmp_path):
    """Factory: an executable that answers -h like LIGGGHTS and then runs the given shell body."""

    def make(body: str) -> Path:
        path = tmp_path / "fake_liggghts"
        path.write_text(
            "#!/bin/sh\n"
            'if [ "$1" = "-h" ]; then echo "LIGGGHTS (Version LIGGGHTS-PUBLIC 3.8.0, fake)"; '
            "echo sintering; exit 0; fi\n" + body + "\n"
        )
        path.chmod(path.stat().st_mode | stat.S_IXUSR | stat.S_IXGRP | stat.S_IXOTH)
        return path

    return make


@pytest.fixture
def clean_env(monkeypatch, tmp_path):
    """No engine override and an empty cache."""
    monkeypatch.delenv("SINTERFLOW_LIGGGHTS", raising=False)
    monkeypatch.setenv("SINTERFLOW_HOME", str(tmp_path / "home"))
    return os.environ


@pytest.fixture
def run_cli():
    """Run the installed `sinterflow` console script (a real subprocess); returns CompletedProcess."""
    import shutil
    import subprocess
    import sys

    script = Path(sys.executable).parent / "sinterflow"
    command = str(script) if script.is_file() else shutil.which("sinterflow")
    assert command, "the sinterflow console script is not installed (pip install -e .)"

    def run(*args, timeout: float = 120, env: dict | None = None, cwd: Path | None = None):
        return subprocess.run([command, *map(str, args)], capture_output=True, text=True, timeout=timeout,
                              env=env, cwd=cwd or PROJECT_DIR)

    return run
