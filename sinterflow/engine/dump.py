"""Read LIGGGHTS dumps: the local dump of per-contact values and the custom dump of per-atom values.

The column lists below are the single description of both dumps: the deck templates write their dump
commands from them (`local_dump_command`, `atom_dump_command`) and the parsers read them back by name.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sinterflow.errors import EngineError

CONTACT_COMPUTE = "contacts"
CONTACT_COMPUTE_COMMAND = f"compute         {CONTACT_COMPUTE} all pair/gran/local id delta history"
# (name, column of `compute pair/gran/local id delta history`, printf format, unit). The compute's columns are
# id1 id2 id-extra (3, "id"), then the model's history delta_p, regime, f_n (3), then delta (1).
CONTACT_COLUMNS = (
    ("id1", 1, "%.0f", "1"),
    ("id2", 2, "%.0f", "1"),
    ("plastic_overlap", 4, "%.17g", "m"),
    ("regime", 5, "%.17g", "1"),
    ("normal_force", 6, "%.17g", "N"),
    ("overlap", 7, "%.17g", "m"),
)
CONTACT_VALUES = tuple(name for name, *_ in CONTACT_COLUMNS[2:])

# (name, dump custom keyword, printf format, unit): OVITO reads these names (id type x y z radius) as they are.
ATOM_COLUMNS = (
    ("id", "id", "%d", "1"), ("type", "type", "%d", "1"),
    ("x", "x", "%.17g", "m"), ("y", "y", "%.17g", "m"), ("z", "z", "%.17g", "m"),
    ("radius", "radius", "%.17g", "m"),
    ("vx", "vx", "%.10g", "m/s"), ("vy", "vy", "%.10g", "m/s"), ("vz", "vz", "%.10g", "m/s"),
)


def local_dump_command(name: str, every: int, path: str) -> str:
    """The dump and dump_modify lines of the per-contact local dump."""
    columns = " ".join(f"c_{CONTACT_COMPUTE}[{index}]" for _, index, _, _ in CONTACT_COLUMNS)
    formats = " ".join(fmt for _, _, fmt, _ in CONTACT_COLUMNS)
    legend = " ".join(f"{n}[{u}]" for n, _, _, u in CONTACT_COLUMNS)
    return (f"# columns: {legend}\n"
            f"dump            {name} all local {every} {path} {columns}\n"
            f'dump_modify     {name} format "{formats}"')


def atom_dump_command(name: str, every: int, path: str) -> str:
    """The dump and dump_modify lines of the per-atom custom dump (sorted by id)."""
    keywords = " ".join(keyword for _, keyword, _, _ in ATOM_COLUMNS)
    formats = " ".join(fmt for _, _, fmt, _ in ATOM_COLUMNS)
    return (f"dump            {name} all custom {every} {path} {keywords}\n"
            f'dump_modify     {name} sort id format "{formats}"')


@dataclass
class DumpBlocks:
    """Steps and one (rows, columns) array per output block of a dump."""

    steps: np.ndarray
    blocks: list[np.ndarray]


def _missing(path: Path) -> EngineError:
    return EngineError(f"The engine finished without writing its dump {path.name}.", run_dir=path.parent,
                       fix="read the engine log in that directory.")


def read_blocks(path: Path, num_outputs: int, num_columns: int) -> DumpBlocks:
    """The first num_outputs blocks of a LIGGGHTS local or custom dump, each as a float array."""
    path = Path(path)
    if not path.is_file():
        raise _missing(path)
    steps: list[int] = []
    blocks: list[np.ndarray] = []
    try:
        with open(path) as handle:
            lines = iter(handle)
            for line in lines:
                if not line.startswith("ITEM: TIMESTEP"):
                    continue
                step = int(next(lines))
                next(lines)
                count = int(next(lines))
                while not next(lines).startswith(("ITEM: ENTRIES", "ITEM: ATOMS")):
                    pass
                text = "".join(next(lines) for _ in range(count))
                values = np.array(text.split(), dtype=float)
                if values.size != count * num_columns:
                    raise ValueError(f"{values.size} values for {count} rows of {num_columns} columns")
                steps.append(step)
                blocks.append(values.reshape(count, num_columns))
                if len(steps) >= num_outputs:
                    break
    except (StopIteration, ValueError, IndexError) as exc:
        raise EngineError(f"The dump {path.name} is truncated or malformed in output block {len(steps)} "
                          f"({type(exc).__name__}: {exc or 'end of file'}).", run_dir=path.parent,
                          fix="read the engine log in that directory; the run may have been cut short.") from None
    if len(steps) < num_outputs:
        raise EngineError(f"The dump {path.name} holds {len(steps)} outputs, {num_outputs} were expected: the run "
                          "ended early.", run_dir=path.parent, fix="read the engine log in that directory.")
    return DumpBlocks(np.asarray(steps), blocks)


def read_contact_dump(path: Path, num_outputs: int) -> DumpBlocks:
    """Per-output arrays of CONTACT_COLUMNS, each contact once (id1 < id2), sorted by (id1, id2)."""
    dump = read_blocks(path, num_outputs, len(CONTACT_COLUMNS))
    for k, block in enumerate(dump.blocks):
        if len(block):
            ids = np.sort(block[:, :2], axis=1)
            block = np.column_stack([ids, block[:, 2:]])
            _, first = np.unique(ids, axis=0, return_index=True)   # a contact listed twice (MPI ghosts) once
            dump.blocks[k] = block[np.sort(first)]
            order = np.lexsort((dump.blocks[k][:, 1], dump.blocks[k][:, 0]))
            dump.blocks[k] = dump.blocks[k][order]
    return dump


def read_local_dump(path: Path, pair_atoms: list[tuple[int, int]], num_outputs: int) -> dict[str, np.ndarray]:
    """Per-pair arrays (pairs, outputs) of each contact value, 'in_contact' and 'step', for the given atom pairs."""
    dump = read_contact_dump(path, num_outputs)
    index = {tuple(sorted(ids)): k for k, ids in enumerate(pair_atoms)}
    shape = (len(pair_atoms), num_outputs)
    out = {name: np.zeros(shape) for name in CONTACT_VALUES}
    out["in_contact"] = np.zeros(shape, dtype=bool)
    for k, block in enumerate(dump.blocks):
        for row in block:
            pair = index.get((int(row[0]), int(row[1])))
            if pair is None:
                continue
            for j, name in enumerate(CONTACT_VALUES):
                out[name][pair, k] = row[2 + j]
            out["in_contact"][pair, k] = True
    out["step"] = dump.steps
    return out


def read_atom_dump(path: Path, num_outputs: int) -> DumpBlocks:
    """Per-output arrays of ATOM_COLUMNS (rows sorted by id)."""
    dump = read_blocks(path, num_outputs, len(ATOM_COLUMNS))
    dump.blocks = [b[np.argsort(b[:, 0], kind="stable")] for b in dump.blocks]
    return dump
