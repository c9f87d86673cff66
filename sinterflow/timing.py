"""Run a command and record its wall time (used by `make paper` to print the time per target)."""

from __future__ import annotations

import fcntl
import subprocess
import sys
import time
from pathlib import Path


def main(argv: list[str] | None = None) -> int:
    """python -m sinterflow.timing TIMINGS.csv TARGET -- COMMAND..."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 4 or argv[2] != "--":
        print("usage: python -m sinterflow.timing TIMINGS.csv TARGET -- COMMAND...", file=sys.stderr)
        return 2
    timings, target, command = Path(argv[0]), argv[1], argv[3:]
    started = time.perf_counter()
    code = subprocess.call(command)
    wall = time.perf_counter() - started
    print(f"[paper] {target}: {wall:.1f} s" + ("" if code == 0 else f" (failed, exit {code})"), file=sys.stderr)
    if code == 0:
        timings.parent.mkdir(parents=True, exist_ok=True)
        with open(timings, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            if handle.tell() == 0:
                handle.write("target,wall_time_s\n")
            handle.write(f"{target},{wall:.2f}\n")
    return code


if __name__ == "__main__":
    raise SystemExit(main())
