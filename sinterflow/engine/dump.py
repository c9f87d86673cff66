"""Parse the engine's local dump of per-contact values (templates/pairs.in.j2)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from sinterflow.errors import EngineError

# Columns written per contact, in order (see the dump command of templates/pairs.in.j2).
COLUMNS = ("id1", "id2", "plastic_overlap", "regime", "normal_force", "overlap")


# Less free space than this on the run directory's file system means the engine ran out of disk.
_FULL_DISK_BYTES = 1 << 20


def _full_disk_error(path: Path) -> EngineError | None:
    """An EngineError naming a full disk when the dump's file system has (almost) no space left, else None."""
    try:
        stat = os.statvfs(path.parent)
    except OSError:
        return None
    free = stat.f_bavail * stat.f_frsize
    if free >= _FULL_DISK_BYTES:
        return None
    return EngineError(f"The engine could not write its dump {path.name}: the disk is full ({free} bytes free).",
                       run_dir=path.parent, fix="free space or choose an --output on another disk, then run again.")


def read_local_dump(path: Path, num_pairs: int, num_outputs: int) -> dict[str, np.ndarray]:
    """Per-pair arrays (num_pairs, num_outputs) of each column, plus 'step' (num_outputs,)."""
    path = Path(path)
    if not path.is_file():
        raise EngineError(f"The engine finished without writing its dump {path.name}.", run_dir=path.parent,
                          fix="read the engine log in that directory.")
    shape = (num_pairs, num_outputs)
    out = {name: np.zeros(shape) for name in ("plastic_overlap", "regime", "normal_force", "overlap")}
    out["in_contact"] = np.zeros(shape, dtype=bool)
    steps: list[int] = []
    with open(path) as handle:
        lines = iter(handle)
        try:
            _parse_blocks(lines, steps, out, num_pairs, num_outputs)
        except (StopIteration, ValueError, IndexError) as exc:
            full = _full_disk_error(path)
            if full is not None:
                raise full from None
            raise EngineError(f"The dump {path.name} is truncated or malformed in output block {len(steps)} "
                              f"({type(exc).__name__}: {exc or 'end of file'}).", run_dir=path.parent,
                              fix="read the engine log in that directory; the run may have been cut short.") from None
    if len(steps) < num_outputs:
        full = _full_disk_error(path)
        if full is not None:
            raise full
        raise EngineError(f"The dump {path.name} holds {len(steps)} outputs, {num_outputs} were expected: the run "
                          "ended early.", run_dir=path.parent, fix="read the engine log in that directory.")
    out["step"] = np.asarray(steps[:num_outputs])
    return out


def _parse_blocks(lines, steps: list[int], out: dict[str, np.ndarray], num_pairs: int,
                  num_outputs: int) -> None:
    """Fill out[...] and steps from the dump's blocks (raises StopIteration on a truncated block)."""
    for line in lines:
        if not line.startswith("ITEM: TIMESTEP"):
            continue
        step = int(next(lines))
        next(lines)
        count = int(next(lines))
        while not next(lines).startswith("ITEM: ENTRIES"):
            pass
        k = len(steps)
        steps.append(step)
        if k >= num_outputs:
            break
        for _ in range(count):
            row = next(lines).split()
            id1, id2 = int(float(row[0])), int(float(row[1]))
            pair = (min(id1, id2) - 1) // 2
            if pair >= num_pairs or max(id1, id2) != 2 * pair + 2:
                continue
            values = [float(v) for v in row[2:6]]
            out["plastic_overlap"][pair, k] = values[0]
            out["regime"][pair, k] = values[1]
            out["normal_force"][pair, k] = values[2]
            out["overlap"][pair, k] = values[3]
            out["in_contact"][pair, k] = True
