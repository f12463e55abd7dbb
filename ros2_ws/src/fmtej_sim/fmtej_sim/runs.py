"""
Many offline closed loops at once: here, on a local process pool, or on a Dask cluster.

A task is ``(key, controller name, parsed scenario)``; its result the run's numeric metrics
(:func:`fmtej_sim.experiment.simulate`). The studies (``fmtej-study-loop``), the sweeps and the
tuner (``fmtej-sweep``, ``fmtej-tune``) all run theirs through :func:`execute`.

Engines: ``'compiled'`` (the default) runs every task the compiled loop covers there
(:mod:`fmtej_sim.batch`, the same loop as the Python one to rounding, a few hundred times
faster) and the rest on the Python path; ``'python'`` runs them all on the Python path, the
reference (:func:`fmtej_sim.experiment.run_closed_loop`).
"""

from collections.abc import Callable, Sequence
from functools import partial
import multiprocessing
from typing import Any

from fmtej_sim.experiment import simulate

Task = tuple[Any, str, Any]

ENGINES = ('compiled', 'python')


def run_one(task: Task) -> tuple[Any, dict[str, Any]]:
    """Run one task in this process: (key, controller, scenario) -> (key, metrics)."""
    key, controller, scenario = task
    metrics = simulate(scenario, controller)[1]
    return key, {k: v for k, v in metrics.items() if not isinstance(v, str)}


def run_chunk(tasks: Sequence[Task], engine: str = 'compiled') -> dict[Any, dict[str, Any]]:
    """
    Run a chunk of tasks in this process with ``engine`` (:data:`ENGINES`); {key: metrics}.

    Each run's metrics say which loop ran it: ``engine`` is 'compiled' or 'python'.
    """
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {ENGINES}, got {engine!r}')
    out: dict[Any, dict[str, Any]] = {}
    if engine == 'compiled':
        from fmtej_sim.batch import run_tasks
        done, tasks = run_tasks(tasks)
        out = {key: {**metrics, 'engine': 'compiled'} for key, metrics in done.items()}
    out.update((key, {**metrics, 'engine': 'python'}) for key, metrics in map(run_one, tasks))
    return out


def execute(tasks: Sequence[Task], jobs: int = 1, scheduler: Any = None, chunk: int = 4,
            done: Callable[[int], Any] | None = None,
            engine: str = 'compiled') -> dict[Any, dict[str, Any]]:
    """
    Run the tasks in chunks: here (one job), on a local process pool, or on Dask.

    ``scheduler``: a Dask scheduler address (``tcp://HOST:8786``) or a
    ``dask.distributed.LocalCluster``; None: local processes. ``done(n)`` is called as each
    chunk of n tasks comes back. ``engine``: :data:`ENGINES`.
    """
    if engine not in ENGINES:
        raise ValueError(f'engine must be one of {ENGINES}, got {engine!r}')
    if engine == 'compiled' and scheduler is None and jobs > 1:
        # Compiled once here, inherited by the forked workers.
        from fmtej_sim.batch import prepare
        prepare(tasks)
    run_chunk_with = partial(run_chunk, engine=engine)
    chunks = [list(tasks[i:i + chunk]) for i in range(0, len(tasks), max(1, chunk))]
    out: dict[Any, dict[str, Any]] = {}

    def take(part):
        out.update(part)
        if done is not None:
            done(len(part))
    if scheduler is not None:
        from distributed import as_completed, Client     # dask.distributed
        with Client(scheduler) as client:
            for future in as_completed(client.map(run_chunk_with, chunks, pure=False)):
                take(future.result())
    elif jobs <= 1:
        for part in map(run_chunk_with, chunks):
            take(part)
    else:
        with multiprocessing.get_context('fork').Pool(jobs) as pool:
            for part in pool.imap_unordered(run_chunk_with, chunks):
                take(part)
    return out
