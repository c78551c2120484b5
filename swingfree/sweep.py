"""Independent tasks (cells of a chart, draws of a study) on dask.distributed, or serially.

``run(fn, tasks, settings)`` evaluates ``fn(*args)`` for every ``args`` in
``tasks`` and returns the results in task order:

- ``SweepSettings(workers=1)`` (or ``serial=True``): in this process, in order,
  no cluster: the reference path, with the same numbers;
- by default a ``distributed.LocalCluster`` that ``run`` starts and stops: worker
  *processes* with one thread each (CasADi objects are not thread-safe), one
  per core unless ``workers`` says otherwise;
- ``scheduler="tcp://HOST:PORT"``: the workers of an existing cluster (the
  cluster is left running; only the client is closed).

``fn`` must be a module-level function (it is pickled by name) taking plain
arguments (numbers, strings, tuples). It should build what it needs through
per-process caches (``Excavator.from_params``, ``planner_for`` and
``functools.lru_cache`` builders keyed by parameters), so every worker
builds a model and a planner once and reuses them for all its tasks: no
solver is ever shipped with a task. Tasks are submitted with ``pure=False``;
a task that draws random numbers must get its seed as an argument
(``task_seeds``), so that serial and parallel runs draw the same numbers.
A progress bar (tqdm over ``as_completed``) goes to stderr.

Small tasks go in *batches*: one dask task runs several consecutive calls
(``SweepSettings.batch``; by default enough tasks per batch that each worker
gets about ``BATCHES_PER_WORKER`` batches), so the scheduler's per-task cost
and the pickling of arguments shared by many tasks (pickle stores an object
that recurs in one batch once) are paid per batch, not per task.

Tasks of unequal size: ``run(..., costs=...)`` takes each task's expected cost
(e.g. seconds; only the ratios matter). The tasks then go largest first
(longest-processing-time-first list scheduling: no long task starts last while
the other workers idle), in batches of about equal cost that shrink towards the
end (each about the remaining cost / (``BATCHES_PER_WORKER`` x workers)), so the
last batches are small and the workers finish together. The results are in task
order as always; a serial run ignores ``costs``. A local cluster's scheduler gives
each worker one batch at a time (``WORKER_SATURATION``): list scheduling in that order.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
import time
from dataclasses import dataclass

import numpy as np

from . import metrics
from .errors import SwingfreeError
from .model import EMPTY_HOOK_MASS, Excavator
from .problem import load_problem
from .simulate import simulate

BATCHES_PER_WORKER = 8  #: automatic batching: about this many batches per worker (load balance vs overhead)
#: the local cluster's scheduler sends a worker its next batch only when it is free (dask's default, 1.1, gives a
#: one-thread worker two: at the end one worker can idle while the other still holds a batch it has not begun)
WORKER_SATURATION = 1.0


@dataclass(frozen=True)
class SweepSettings:
    """How independent tasks are run."""

    #: local worker processes, one thread each; None: one per core; 1: serial, in this process
    workers: int | None = None
    #: address of an existing dask scheduler (e.g. tcp://127.0.0.1:8786); overrides workers
    scheduler: str | None = None
    serial: bool = False             #: run in this process, in order, without any cluster
    progress: bool = True            #: show a progress bar on stderr
    connect_timeout: float = 30.0    #: seconds to reach the scheduler, or for the local workers to start
    #: tasks per dask task (consecutive tasks run together in one worker); None: about
    #: ``BATCHES_PER_WORKER`` batches per worker
    batch: int | None = None

    def __post_init__(self):
        if self.workers is not None and (isinstance(self.workers, bool) or not isinstance(self.workers, int)
                                         or self.workers < 1):
            raise SwingfreeError(f"workers must be a whole number >= 1, got {self.workers!r}")
        if self.scheduler is not None and "://" not in str(self.scheduler):
            raise SwingfreeError(f"scheduler must be an address such as tcp://127.0.0.1:8786, got {self.scheduler!r}")
        if self.batch is not None and (isinstance(self.batch, bool) or not isinstance(self.batch, int)
                                       or self.batch < 1):
            raise SwingfreeError(f"batch must be a whole number >= 1 (tasks per dask task) or None, got {self.batch!r}")

    @property
    def is_serial(self) -> bool:
        """True when the tasks run in this process."""
        return self.scheduler is None and (self.serial or self.workers == 1)

    def batch_size(self, n_tasks: int, n_workers: int) -> int:
        """Tasks per batch for ``n_tasks`` tasks on ``n_workers`` workers."""
        if self.batch is not None:
            return self.batch
        return max(1, n_tasks // (BATCHES_PER_WORKER * max(1, n_workers)))

    def n_workers(self) -> int:
        """Local worker processes to start: ``workers``, or one per core available to this process."""
        if self.workers is not None:
            return self.workers
        try:
            return len(os.sched_getaffinity(0))
        except AttributeError:  # pragma: no cover - not Linux
            return os.cpu_count() or 1


def task_seeds(seed: int, n: int) -> list[int]:
    """``n`` independent, reproducible seeds for the tasks of a study seeded with ``seed``.

    Child seeds of ``numpy.random.SeedSequence(seed)``: task i gets the same seed whether the
    tasks run serially or on any number of workers.
    """
    return [int(s.generate_state(1)[0]) for s in np.random.SeedSequence(seed).spawn(n)]


def _bar(total: int, label: str, enabled: bool):
    from tqdm import tqdm

    return tqdm(total=total, desc=label, unit="task", disable=not enabled, leave=False)


def run(fn, tasks, settings: SweepSettings | None = None, label: str = "tasks", costs=None) -> list:
    """``[fn(*args) for args in tasks]``, on dask.distributed unless ``settings`` says serial.

    Parameters
    ----------
    fn : callable
        Module-level function; its arguments and result must pickle.
    tasks : sequence of tuples
        Arguments of each call.
    settings : SweepSettings
    label : str
        Text of the progress bar.
    costs : sequence of float, optional
        Each task's expected cost (>= 0, any unit): on a cluster the tasks run largest first in batches of about
        equal cost (``cost_batches``). None: in task order, in batches of ``SweepSettings.batch_size``.

    Returns
    -------
    list
        One result per task, in task order. The first task that raises stops the run
        (the remaining tasks are cancelled) and its exception is raised here.
    """
    settings = settings or SweepSettings()
    tasks = [tuple(a) for a in tasks]
    if costs is not None:
        costs = [float(c) for c in costs]
        if len(costs) != len(tasks) or not all(c >= 0.0 and math.isfinite(c) for c in costs):
            raise SwingfreeError(f"costs: expected one finite cost >= 0 per task ({len(tasks)}), got {len(costs)}")
    if settings.is_serial:
        out = []
        with _bar(len(tasks), label, settings.progress) as bar:
            for args in tasks:
                out.append(fn(*args))
                bar.update()
        return out
    with _client(settings) as client:
        return _gather(client, fn, tasks, settings, label, costs)


def run_batch(fn, batch: list) -> list:
    """A dask task: ``[fn(*args) for args in batch]`` (``batch``: consecutive tasks of ``run``)."""
    return [fn(*args) for args in batch]


def cost_batches(costs, n_workers: int, batch: int | None = None) -> list[list[int]]:
    """Task indices in batches, largest expected cost first (``costs``: one per task).

    With ``batch``, batches of that many tasks in that order; otherwise each batch collects tasks until it holds
    about the remaining cost / (``BATCHES_PER_WORKER`` x ``n_workers``): a task costlier than that is a batch of
    its own, and the batches shrink towards the end (the last ones are the cheapest tasks, a few at a time).
    """
    order = sorted(range(len(costs)), key=lambda i: (-costs[i], i))
    if batch is not None:
        return [order[i:i + batch] for i in range(0, len(order), batch)]
    share = BATCHES_PER_WORKER * max(1, n_workers)
    remaining = float(sum(costs))
    batches, current, held = [], [], 0.0
    target = remaining / share
    for i in order:
        current.append(i)
        held += costs[i]
        if held > 0.0 and held >= target:  # (tasks of no cost go together into the last batch)
            batches.append(current)
            remaining -= held
            current, held, target = [], 0.0, remaining / share
    if current:
        batches.append(current)
    return batches


def _gather(client, fn, tasks, settings: SweepSettings, label: str, costs=None) -> list:
    from distributed import as_completed

    n_workers = len(client.scheduler_info().get("workers", {})) or settings.n_workers()
    if costs is None:
        size = settings.batch_size(len(tasks), n_workers)
        groups = [list(range(i, min(i + size, len(tasks)))) for i in range(0, len(tasks), size)]
    else:
        groups = cost_batches(costs, n_workers, settings.batch)
    # earlier batches first (dask runs higher priorities first): the largest tasks when ``costs`` are given
    futures = [client.submit(run_batch, fn, [tasks[i] for i in g], pure=False, priority=len(groups) - j)
               for j, g in enumerate(groups)]
    index = {f.key: j for j, f in enumerate(futures)}
    results = [None] * len(tasks)
    try:
        with _bar(len(tasks), label, settings.progress) as bar:
            for future in as_completed(futures):
                j = index[future.key]
                for i, r in zip(groups[j], future.result()):  # raises the task's exception
                    results[i] = r
                bar.update(len(groups[j]))
    except BaseException:
        client.cancel(futures)
        raise
    return results


class _client:
    """Context manager: a dask Client on a LocalCluster it owns, or on an existing scheduler."""

    def __init__(self, settings: SweepSettings):
        self.settings = settings
        self.cluster = None
        self.client = None

    def __enter__(self):
        from distributed import Client, LocalCluster

        s = self.settings
        try:
            if s.scheduler is not None:
                self.client = Client(s.scheduler, timeout=s.connect_timeout)
            else:
                import dask

                with dask.config.set({"distributed.scheduler.worker-saturation": WORKER_SATURATION}):
                    self.cluster = LocalCluster(n_workers=s.n_workers(), threads_per_worker=1, processes=True,
                                                dashboard_address=None, host="127.0.0.1",
                                                silence_logs=logging.ERROR)
                self.client = Client(self.cluster, timeout=s.connect_timeout)
                self.client.wait_for_workers(s.n_workers(), timeout=s.connect_timeout)
        except (OSError, TimeoutError) as exc:
            self.__exit__(None, None, None)
            where = s.scheduler or f"a local cluster of {s.n_workers()} workers"
            raise SwingfreeError(f"cannot reach {where}: {exc}") from exc
        return self.client

    def __exit__(self, *exc):
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()
        return False


@functools.lru_cache(maxsize=16)
def _problem(path: str):
    """A problem file, read once per process."""
    return load_problem(path)


def quintic_summary(problem_path: str, mass: float) -> dict:
    """A sweep task: the summary of a problem's quintic with the payload mass replaced by ``mass`` [kg].

    The worker reads the problem and builds the model once per mass (both cached per
    process); the result is plain numbers, plus the task's wall time and worker process.
    """
    t = time.perf_counter()
    problem = _problem(str(problem_path))
    model = Excavator.from_params(problem.model.params.replace(m5=max(float(mass), EMPTY_HOOK_MASS)))
    result = simulate(dataclasses.replace(problem, model=model))
    s = metrics.summarize(result)
    keys = ("min_us_dyn", "t_min_us_dyn", "max_dy_A", "residual_swing_deg", "liftoff_time")
    return {**{k: s[k] for k in keys}, "mass": float(mass), "wall_s": time.perf_counter() - t, "pid": os.getpid()}
