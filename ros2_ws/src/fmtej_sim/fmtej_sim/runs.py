"""
Many offline closed loops at once: here, on a local process pool, or on a Dask cluster.

A task is ``(key, controller name, parsed scenario)``; its result the run's numeric metrics
(:func:`fmtej_sim.experiment.simulate`). The studies (``fmtej-study-loop``), the sweeps and the
tuner (``fmtej-sweep``, ``fmtej-tune``) all run theirs through :func:`execute`.
"""

from collections.abc import Callable, Sequence
import multiprocessing
from typing import Any

from fmtej_sim.experiment import simulate

Task = tuple[Any, str, Any]


def run_one(task: Task) -> tuple[Any, dict[str, Any]]:
    """Run one task in this process: (key, controller, scenario) -> (key, metrics)."""
    key, controller, scenario = task
    metrics = simulate(scenario, controller)[1]
    return key, {k: v for k, v in metrics.items() if not isinstance(v, str)}


def run_chunk(tasks: Sequence[Task]) -> dict[Any, dict[str, Any]]:
    """Run a chunk of tasks in this process; {key: metrics}."""
    return dict(run_one(task) for task in tasks)


def execute(tasks: Sequence[Task], jobs: int = 1, scheduler: Any = None, chunk: int = 4,
            done: Callable[[int], Any] | None = None) -> dict[Any, dict[str, Any]]:
    """
    Run the tasks in chunks: here (one job), on a local process pool, or on Dask.

    ``scheduler``: a Dask scheduler address (``tcp://HOST:8786``) or a
    ``dask.distributed.LocalCluster``; None: local processes. ``done(n)`` is called as each
    chunk of n tasks comes back.
    """
    chunks = [list(tasks[i:i + chunk]) for i in range(0, len(tasks), max(1, chunk))]
    out: dict[Any, dict[str, Any]] = {}

    def take(part):
        out.update(part)
        if done is not None:
            done(len(part))
    if scheduler is not None:
        from distributed import as_completed, Client     # dask.distributed
        with Client(scheduler) as client:
            for future in as_completed(client.map(run_chunk, chunks, pure=False)):
                take(future.result())
    elif jobs <= 1:
        for part in map(run_chunk, chunks):
            take(part)
    else:
        with multiprocessing.get_context('fork').Pool(jobs) as pool:
            for part in pool.imap_unordered(run_chunk, chunks):
                take(part)
    return out
