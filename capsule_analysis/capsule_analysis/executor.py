"""Where sweep tasks run: a local process pool by default, a Dask distributed cluster when given
a scheduler address. Both are `concurrent.futures.Executor`s (Dask's through
`Client.get_executor()`), so the sweeps have one code path: submit every task, collect results
as they complete (`run_all`).
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing as mp
import os
import sys
from contextlib import contextmanager
from typing import Any, Callable, Iterator, Sequence

from .sweeps import SweepInputError

DEFAULT_CONNECT_TIMEOUT = 10.0   # [s] to reach a Dask scheduler before giving up


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def connect_scheduler(address: str, timeout: float = DEFAULT_CONNECT_TIMEOUT):
    """A dask.distributed Client on `address`, or SweepInputError naming the address."""
    try:
        from distributed import Client
    except ImportError as exc:   # pragma: no cover - dask is pinned in requirements
        raise SweepInputError(f"--scheduler needs dask.distributed: {exc}") from None
    try:
        return Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SweepInputError(f"cannot reach the Dask scheduler at {address!r} within {timeout:g} s: "
                              f"{exc.__class__.__name__}: {exc}") from None


@contextmanager
def open_executor(scheduler: str | None = None, workers: int | None = None,
                  client: Any = None, timeout: float = DEFAULT_CONNECT_TIMEOUT) -> Iterator[cf.Executor]:
    """The executor for a sweep: Dask when `scheduler` (an address) or `client` is given, else a
    local process pool of `workers` processes (default: the cores this process may use).

    The pool's workers are forked from a server process that has imported the model already
    (numba's compiled kernels are loaded from the on-disk cache once there, not once per task).
    """
    if client is not None or scheduler:
        own = client is None
        client = client or connect_scheduler(scheduler, timeout)
        try:
            yield client.get_executor()
        finally:
            if own:
                client.close()
        return
    n = workers or default_workers()
    if n < 1:
        raise SweepInputError(f"--workers {n}: must be at least 1")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["capsule_analysis.sweeps"])
    pool = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx)
    try:
        yield pool
    finally:
        # on an interrupt, do not wait for queued tasks: cancel them and stop the workers
        pool.shutdown(wait=True, cancel_futures=True)


def run_all(executor: cf.Executor, fn: Callable, items: Sequence[Any],
            on_result: Callable[[int, Any], None]) -> None:
    """Submit fn(item) for every item, call on_result(index, result) as each completes.
    Exceptions of a task propagate (after the others are cancelled)."""
    futures = {executor.submit(fn, it): i for i, it in enumerate(items)}
    try:
        for fut in cf.as_completed(futures):
            on_result(futures[fut], fut.result())
    except BaseException:
        for fut in futures:
            fut.cancel()
        raise


def run_resumable(executor: cf.Executor, fn: Callable, tasks: Sequence[Any], writer, *, total: int, initial: int,
                  desc: str, progress: bool = True, mininterval: float = 0.5) -> bool:
    """Run fn(task) for every task under a progress bar, each finished task's rows into `writer`
    (a runs.csv writer: rows on disk as they come, so the same command resumes from them), then
    close the writer. True when every task finished; False on Ctrl-C, said on stderr, the
    finished rows kept. (The trial's and the crossing-probability sweep's loop.)"""
    from tqdm import tqdm

    try:
        with tqdm(total=total, initial=initial, desc=desc, unit="run", disable=not progress,
                  mininterval=mininterval, dynamic_ncols=True) as bar:
            def on_result(_i, rows):
                writer.add(rows)
                bar.update(len(rows))
            run_all(executor, fn, tasks, on_result)
        return True
    except KeyboardInterrupt:
        print(f"\ninterrupted: keeping the {len(writer.rows)} runs finished (rerun the same command to resume)",
              file=sys.stderr)
        return False
    finally:
        writer.close()


def run_sweep(tasks: Sequence, executor: cf.Executor, writer, desc: str = "sweep",
              progress: bool = True) -> bool:
    """Run sweep tasks (sweeps.Task) on `executor`, streaming every finished task's points into
    `writer` (sweeps.ResultWriter) under a tqdm progress bar. Returns True when every task
    finished; on KeyboardInterrupt the points finished so far are in the writer's files and
    the interrupt propagates."""
    from tqdm import tqdm

    from .sweeps import run_task

    total = sum(len(t) for t in tasks)
    with tqdm(total=total, desc=desc, unit="pt", disable=not progress, mininterval=0.5,
              dynamic_ncols=True) as bar:
        def on_result(_i, results):
            writer.add(results)
            bar.update(len(results))

        run_all(executor, run_task, list(tasks), on_result)
    return True
