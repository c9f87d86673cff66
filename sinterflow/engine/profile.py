"""Where the LIGGGHTS engine lives on this machine (the "profile", apart from the deck "template")."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from dataclasses import asdict, dataclass
from functools import lru_cache
from pathlib import Path

from sinterflow.engine import build
from sinterflow.errors import EngineError
from sinterflow.paths import sinterflow_home

ENV_VAR = "SINTERFLOW_LIGGGHTS"


@dataclass(frozen=True)
class Engine:
    """A LIGGGHTS binary with the sintering model: path, hash, version, models."""

    path: str
    hash: str
    liggghts_version: str
    models: tuple[str, ...]
    origin: str

    def to_dict(self) -> dict:
        """Plain-data form for engine info --json and summaries."""
        data = asdict(self)
        data["models"] = list(self.models)
        return data


@lru_cache(maxsize=8)
def _probe_binary(path: str, mtime: float) -> tuple[str, str, tuple[str, ...]]:
    """Version, content hash and sintering-model presence of a user-supplied binary."""
    digest = build.sha256_file(Path(path))[:16]
    try:
        # in a scratch directory: LIGGGHTS writes log.liggghts into its working directory even for -h
        with tempfile.TemporaryDirectory(prefix="sinterflow-probe-") as scratch:
            out = subprocess.run([path, "-h"], capture_output=True, text=True, timeout=30, cwd=scratch).stdout
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise EngineError(f"The engine {path} could not be started ({exc}).",
                          fix="point SINTERFLOW_LIGGGHTS or --engine at a working LIGGGHTS binary, or "
                              "run `sinterflow engine build`.") from exc
    match = re.search(r"LIGGGHTS \(Version (?:LIGGGHTS-[A-Z]+ )?([0-9][0-9.]*)", out)
    version = match.group(1).strip() if match else "unknown"
    models = ("sintering",) if re.search(r"\bsintering\b", out) else ()
    return version, digest, models


def find_engine(explicit: str | os.PathLike | None = None) -> Engine:
    """The engine to run: --engine, then $SINTERFLOW_LIGGGHTS, then the cached build."""
    chosen = explicit or os.environ.get(ENV_VAR)
    if chosen:
        origin = "--engine" if explicit else ENV_VAR
        path = shutil.which(str(chosen)) or str(chosen)
        if not Path(path).is_file() or not os.access(path, os.X_OK):
            raise EngineError(f"The engine given by {origin} ({chosen}) is not an executable file.",
                              fix=f"correct {origin}, or unset it and run `sinterflow engine build`.")
        version, digest, models = _probe_binary(str(Path(path).resolve()), Path(path).stat().st_mtime)
        if "sintering" not in models:
            raise EngineError(f"The engine given by {origin} ({chosen}) has no 'sintering' contact model "
                              "(its -h output does not list it).",
                              fix=f"unset {origin} to use the engine built by `sinterflow engine build`, or point "
                                  "it at a binary built by it.")
        return Engine(str(Path(path).resolve()), digest, version, models, origin)
    home = sinterflow_home()
    current = home / "current.json"
    if not current.is_file():
        raise EngineError(f"No LIGGGHTS engine has been built yet (nothing in {home}).",
                          fix="run `sinterflow engine build` (about 3 minutes), or set SINTERFLOW_LIGGGHTS "
                              "to a LIGGGHTS binary that has the sintering model.")
    record = json.loads(current.read_text())
    key = build.cache_key(record["source_sha256"])
    manifest_path = build.engine_dir(key, home) / "engine.json"
    if key != record["hash"] or not manifest_path.is_file():
        raise EngineError("sinterflow's contact model or build recipe changed since the engine in "
                          f"{home} was built (expected engine {key}, found {record['hash']}).",
                          fix="run `sinterflow engine build` to rebuild it.")
    manifest = json.loads(manifest_path.read_text())
    if not Path(manifest["path"]).is_file():
        raise EngineError(f"The cached engine {manifest['path']} is missing.",
                          fix="run `sinterflow engine build --force`.")
    return Engine(manifest["path"], manifest["hash"], manifest["liggghts_version"],
                  tuple(manifest["models"]), "cache")
