"""Where sinterflow finds its shipped files and keeps its cache."""

from __future__ import annotations

import os
from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
PROJECT_DIR = PACKAGE_DIR.parent
TEMPLATES_DIR = PROJECT_DIR / "templates"
DATA_DIR = PROJECT_DIR / "data"
CONFIGS_DIR = PROJECT_DIR / "configs"
MODEL_SOURCES_DIR = PACKAGE_DIR / "engine" / "liggghts"


def sinterflow_home() -> Path:
    """The cache directory: $SINTERFLOW_HOME, default ~/.cache/sinterflow."""
    env = os.environ.get("SINTERFLOW_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "sinterflow"
