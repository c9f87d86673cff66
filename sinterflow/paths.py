"""Where sinterflow finds its shipped files and keeps its cache.

In a checkout the shipped files live at the repository's top level (templates/, data/, configs/); an installed
wheel carries the same directories inside the package (sinterflow/templates, ...).  The package copy wins
when it exists, so an installed sinterflow never reads files of whatever directory happens to sit beside it.
"""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
PROJECT_DIR = PACKAGE_DIR.parent
"""The checkout's root (only meaningful in a checkout: tests and `make paper` use it)."""


def _shipped(name: str) -> Path:
    """A shipped directory: inside the installed package, else at the checkout's top level."""
    inside = PACKAGE_DIR / name
    return inside if inside.is_dir() else PROJECT_DIR / name


TEMPLATES_DIR = _shipped("templates")
DATA_DIR = _shipped("data")
CONFIGS_DIR = _shipped("configs")
MODEL_SOURCES_DIR = PACKAGE_DIR / "engine" / "liggghts"


def shipped_curve(name: str | Path) -> Path:
    """A measured curve as given, or the shipped one of that file name (data/neck_growth/raw or derived)."""
    path = Path(name)
    if path.exists() or len(path.parts) != 1:
        return path
    for folder in ("raw", "derived"):
        candidate = DATA_DIR / "neck_growth" / folder / path.name
        if candidate.is_file():
            return candidate
    return path


def sinterflow_home() -> Path:
    """The cache directory: $SINTERFLOW_HOME, default ~/.cache/sinterflow."""
    env = os.environ.get("SINTERFLOW_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "sinterflow"
