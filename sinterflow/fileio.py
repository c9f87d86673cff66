"""Writing result files safely: complete or absent, never a stray temporary, a full disk named as such."""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from sinterflow.errors import OutputError

_DISK_ERRORS = {
    errno.ENOSPC: "the disk is full",
    errno.EDQUOT: "the disk quota is exceeded",
    errno.EROFS: "the file system is read-only",
    errno.EACCES: "permission is denied",
    errno.EPERM: "permission is denied",
}


def output_error(path: Path, exc: OSError) -> OutputError:
    """An OutputError that names the file and the cause (full disk, read-only, permission)."""
    cause = _DISK_ERRORS.get(exc.errno or 0, exc.strerror or str(exc))
    return OutputError(f"cannot write {path}: {cause}.",
                       fix="free space or choose a writable --output; everything already written is kept.")


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write text so that the file is either complete (fsynced, then renamed into place) or unchanged."""
    _atomic_write(path, text, "w")


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write bytes (e.g. a gzip stream) so that the file is either complete or unchanged."""
    _atomic_write(path, data, "wb")


def _atomic_write(path: str | Path, payload: str | bytes, mode: str) -> None:
    path = Path(path)
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, mode) as handle:
            handle.write(payload)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        tmp = None
    except OSError as exc:
        raise output_error(path, exc) from None
    finally:
        if tmp is not None:
            try:
                os.unlink(tmp)
            except OSError:
                pass


def plain(value):
    """JSON form of numpy scalars and arrays, paths and NaN (as null)."""
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (np.floating, np.integer, np.bool_)):
        value = value.item()
        return None if isinstance(value, float) and math.isnan(value) else value
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"not JSON serialisable: {type(value)}")


def write_json(path: str | Path, data) -> None:
    """Atomically write data as indented JSON."""
    atomic_write_text(path, json.dumps(data, indent=2, default=plain) + "\n")

