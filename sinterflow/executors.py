"""Where pair simulations execute: local processes or an existing Dask distributed cluster.

A task is a chunk of parameter sets run in one engine launch; results are plain data, so the
executor never changes them (each pair is independent of its chunk: see simulate.simulate_many).
"""

from __future__ import annotations

import concurrent.futures as cf
import logging
import multiprocessing
import os
import re
import signal
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from sinterflow.errors import ConfigError, SinterflowError


class ExecutorError(SinterflowError):
    """The executor itself failed (a Dask scheduler that went away, a worker process that died)."""

    exit_code = 6


def run_chunk(task: dict) -> dict:
    """Run one chunk of pair simulations (executes in a worker); returns plain lists."""
    from sinterflow.engine.profile import Engine
    from sinterflow.physics.parameters import PairParameters
    from sinterflow.simulate import simulate_many

    # the engine was located (and its binary probed) once, by the caller
    engine = Engine(**{**task["engine"], "models": tuple(task["engine"]["models"])})
    params = [PairParameters(**p) for p in task["params"]]
    curves = simulate_many(params, t_end=task["t_end"], output_interval=task["output_interval"],
                           run_dir=Path(task["run_dir"]), engine=engine, timeout_s=task["timeout_s"],
                           halt=task.get("halt", True))
    return {
        "key": task["key"],
        "curves": [{"time_s": c.time_s.tolist(), "a_over_R": c.neck_ratio.tolist(), "regime": c.regime.tolist(),
                    "steps": c.steps, "engine_hash": engine.hash} for c in curves],
    }


def _worker_init(parent: int) -> None:
    """In each local worker: drop the parent's locks, die with the parent, stop cleanly on SIGTERM, leave
    Ctrl-C to the parent (so the output directory's lock is released the moment the parent ends, however it ends).
    """
    from sinterflow.engine.run import PR_SET_PDEATHSIG
    from sinterflow.locking import close_inherited_locks

    close_inherited_locks()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_signal)
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)


def _exit_on_signal(signum, frame) -> None:
    # A worker writes no result file (the parent does), so it can end at once: its engines first.  (An
    # exception would not do: the pool's worker loop catches it and waits for the next task.)
    from sinterflow.engine.run import kill_running_engines
    from sinterflow.fileio import remove_pending_temporaries

    kill_running_engines()
    remove_pending_temporaries()
    os._exit(128 + signum)


class LocalExecutor:
    """Chunks on N local processes (N = 1 runs in this process)."""

    name = "local"

    def __init__(self, jobs: int = 1):
        self.jobs = max(1, int(jobs))
        self._pool: cf.ProcessPoolExecutor | None = None

    def _workers(self) -> cf.ProcessPoolExecutor:
        if self._pool is None:  # started on first use, and again after terminate()
            self._pool = cf.ProcessPoolExecutor(max_workers=self.jobs, mp_context=multiprocessing.get_context("fork"),
                                                initializer=_worker_init, initargs=(os.getpid(),))
        return self._pool

    def start(self) -> None:
        """Start the workers now (with the fork start method the pool forks every worker at its first task), so
        that the caller may start threads afterwards without a later fork inheriting their locks."""
        if self.jobs > 1:
            self._workers().submit(os.getpid).result()

    def run(self, func: Callable[[dict], dict], tasks: Iterable[dict]) -> Iterator[dict]:
        """Yield results as tasks complete."""
        tasks = list(tasks)
        if self.jobs == 1:
            for task in tasks:
                yield func(task)
            return
        futures = [self._workers().submit(func, task) for task in tasks]
        try:
            for future in cf.as_completed(futures):
                try:
                    yield future.result()
                except cf.process.BrokenProcessPool as exc:
                    raise ExecutorError(f"A local worker process died unexpectedly ({exc}). Everything computed "
                                        "so far is kept. Fix: run the same command again with --resume.") from None
        except BaseException:
            for future in futures:
                future.cancel()
            self.terminate()
            raise

    def terminate(self) -> None:
        """Stop the workers now (SIGTERM: each kills the engine it runs), without waiting for their chunks."""
        if self._pool is None:
            return
        processes = list((getattr(self._pool, "_processes", None) or {}).values())
        for process in processes:
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=15)
            if process.is_alive():
                process.kill()
                process.join(timeout=5)
        # A worker stopped while it sent its result leaves part of a frame in the result pipe, and the pool's
        # manager thread waits for the rest; the interpreter's exit joins that thread, so the process would never
        # end.  With every worker gone, closing this process's own write end of the pipe ends that wait (end of
        # file: the thread marks the pool broken and returns).
        if not any(process.is_alive() for process in processes):
            writer = getattr(getattr(self._pool, "_result_queue", None), "_writer", None)
            if writer is not None:
                writer.close()
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._pool = None

    def close(self) -> None:
        """Wait for the workers to finish and stop them (a later run starts new ones)."""
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


class DaskExecutor:
    """Chunks on an existing Dask distributed cluster (dask-jobqueue gives one on SLURM)."""

    name = "dask"

    def __init__(self, address: str, *, timeout_s: float = 30.0):
        check_scheduler_address(address)
        try:
            from dask.distributed import Client
        except ImportError as exc:
            raise ConfigError("the Dask executor needs the 'distributed' package.", field="--executor",
                              fix="pip install 'sinterflow[dask]' (or 'dask[distributed]').") from exc
        self.address = address
        self._futures: list = []
        # distributed logs a lost scheduler as tracebacks; this executor reports it as one paragraph instead
        for name in ["distributed", *logging.root.manager.loggerDict]:
            if name.startswith("distributed"):
                logging.getLogger(name).setLevel(logging.CRITICAL)
        try:
            self.client = Client(address, timeout=timeout_s)
            self.jobs = max(1, sum(self.client.nthreads().values()))
        except Exception as exc:  # OSError, TimeoutError, ValueError of a bad address, distributed's own
            raise ConfigError(f"cannot reach the Dask scheduler at {address} ({type(exc).__name__}: {exc}).",
                              field="--scheduler",
                              fix="start it (`dask scheduler`) or correct the address.") from None

    def run(self, func: Callable[[dict], dict], tasks: Iterable[dict]) -> Iterator[dict]:
        """Yield results as tasks complete; a scheduler that goes away is an ExecutorError, results so far kept."""
        from dask.distributed import as_completed

        try:
            futures = [self.client.submit(func, task, pure=False) for task in tasks]
        except Exception as exc:
            raise self._lost(exc) from None
        self._futures = futures
        try:
            for future in as_completed(futures):
                try:
                    result = future.result()
                except SinterflowError:
                    raise
                except Exception as exc:
                    raise self._lost(exc) from None
                yield result
        except BaseException:
            try:
                self.client.cancel(futures)
            except Exception:
                pass
            raise

    def _lost(self, exc: BaseException) -> ExecutorError:
        detail = " ".join(str(exc).split())
        return ExecutorError(f"The Dask scheduler at {self.address} stopped serving this run "
                             f"({type(exc).__name__}: {detail}). Everything computed so far is kept. Fix: restart "
                             "the scheduler (or use --executor local) and run the same command with --resume.")

    def terminate(self) -> None:
        """Cancel this run's tasks on the cluster and disconnect."""
        try:
            self.client.cancel(list(self._futures))
        except Exception:
            pass
        self.close()

    def close(self) -> None:
        """Disconnect from the scheduler (the cluster itself stays up)."""
        try:
            self.client.close(timeout=10)
        except Exception:
            pass  # a scheduler that is gone cannot be told goodbye


_ADDRESS = re.compile(r"(?:(tcp|tls|ws|wss|ucx|inproc)://)?(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9_.-]+)(?::(\d{1,5}))?/?")


def check_scheduler_address(address: str) -> None:
    """A Dask scheduler address: [tcp|tls|ws|wss|ucx|inproc://]HOST[:PORT]; anything else is a ConfigError."""
    match = _ADDRESS.fullmatch(address.strip()) if isinstance(address, str) else None
    port = match.group(3) if match else None
    if match is None or (port is not None and not 0 < int(port) < 65536):
        raise ConfigError(f"'{address}' is not a Dask scheduler address.", field="--scheduler",
                          fix="give the address the scheduler prints, e.g. tcp://127.0.0.1:8786.")


def make_executor(kind: str = "local", *, jobs: int | None = None, scheduler: str | None = None):
    """The executor the CLI asked for; Dask needs the address of a running scheduler."""
    if kind not in ("local", "dask"):
        raise ConfigError(f"unknown executor '{kind}'.", field="--executor", fix="use local or dask.")
    if kind == "dask":
        if not scheduler:
            raise ConfigError("the Dask executor needs the scheduler's address; it does not start a cluster "
                              "or fall back to local processes.", field="--scheduler",
                              fix="add --scheduler tcp://HOST:PORT (the address `dask scheduler` prints), or use "
                                  "--executor local --jobs N.")
        return DaskExecutor(scheduler)
    if scheduler:
        raise ConfigError("is given but the executor is local.", field="--scheduler",
                          fix="add --executor dask to use that scheduler, or drop --scheduler.")
    return LocalExecutor(jobs or 1)


def default_jobs() -> int:
    """All cores of this machine."""
    return os.cpu_count() or 1

