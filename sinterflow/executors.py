"""Where pair simulations execute: local processes or an existing Dask distributed cluster.

A task is a chunk of parameter sets run in one engine launch; results are plain data, so the
executor never changes them (each pair is independent of its chunk: see simulate.simulate_many).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from sinterflow.errors import ConfigError


def run_chunk(task: dict) -> dict:
    """Run one chunk of pair simulations (executes in a worker); returns plain lists."""
    from sinterflow.engine.profile import Engine
    from sinterflow.physics.parameters import PairParameters
    from sinterflow.simulate import simulate_many

    # the engine was located (and its binary probed) once, by the caller
    engine = Engine(**{**task["engine"], "models": tuple(task["engine"]["models"])})
    params = [PairParameters(**p) for p in task["params"]]
    curves = simulate_many(params, t_end=task["t_end"], output_interval=task["output_interval"],
                           run_dir=Path(task["run_dir"]), engine=engine, timeout_s=task["timeout_s"])
    return {
        "key": task["key"],
        "curves": [{"time_s": c.time_s.tolist(), "a_over_R": c.neck_ratio.tolist(), "regime": c.regime.tolist(),
                    "steps": c.steps, "engine_hash": engine.hash} for c in curves],
    }


class LocalExecutor:
    """Chunks on N local processes (N = 1 runs in this process)."""

    name = "local"

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self._pool = cf.ProcessPoolExecutor(max_workers=self.jobs) if self.jobs > 1 else None

    def run(self, func: Callable[[dict], dict], tasks: Iterable[dict]) -> Iterator[dict]:
        """Yield results as tasks complete."""
        tasks = list(tasks)
        if self._pool is None:
            for task in tasks:
                yield func(task)
            return
        futures = [self._pool.submit(func, task) for task in tasks]
        try:
            for future in cf.as_completed(futures):
                yield future.result()
        except BaseException:
            for future in futures:
                future.cancel()
            raise

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)


class DaskExecutor:
    """Chunks on an existing Dask distributed cluster (dask-jobqueue gives one on SLURM)."""

    name = "dask"

    def __init__(self, address: str):
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ConfigError("the Dask executor needs the 'distributed' package.", field="--executor",
                              fix="pip install 'sinterflow[dask]' (or 'dask[distributed]').") from exc
        try:
            self.client = Client(address, timeout=30)
        except OSError as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {address} ({exc}).", field="--scheduler",
                              fix="start it (`dask scheduler`) or correct the address.") from exc
        self.jobs = max(1, sum(self.client.nthreads().values()))

    def run(self, func: Callable[[dict], dict], tasks: Iterable[dict]) -> Iterator[dict]:
        from dask.distributed import as_completed

        futures = [self.client.submit(func, task, pure=False) for task in tasks]
        try:
            for future in as_completed(futures):
                yield future.result()
        except BaseException:
            self.client.cancel(futures)
            raise

    def close(self) -> None:
        self.client.close()


def make_executor(kind: str = "local", *, jobs: int | None = None, scheduler: str | None = None):
    """The executor the CLI asked for; Dask without an address falls back to local processes."""
    if kind == "dask" and scheduler:
        return DaskExecutor(scheduler)
    if kind not in ("local", "dask"):
        raise ConfigError(f"unknown executor '{kind}'.", field="--executor", fix="use local or dask.")
    return LocalExecutor(jobs or 1)


def default_jobs() -> int:
    """All cores of this machine."""
    return os.cpu_count() or 1

