"""Where a sweep's groups run: in this process, or on a Dask cluster.

The unit of work is one group - (scene, envmap) under the sweep's GT settings:
its ground truth, G-buffer, transfer and every point of it - so each worker
renders each GT once. A group's work is a pure function of its inputs, the
``compute`` an executor is given (:func:`harness.sweep.execute.compute_group`,
a module-level function, so it reaches Dask workers by name): results (rows and image bytes)
come back to the client, which writes them atomically, so resume works the
same everywhere and a retried task recomputes the same numbers. Workers that
share a filesystem also share the GT cache (``$SHBENCH_CACHE_DIR``).

* ``local`` - in process, units written as each finishes;
* ``dask``  - ``distributed``: a ``LocalCluster`` sized to the machine, or an
  existing scheduler (``tcp://HOST:PORT``, e.g. from ``dask-jobqueue``).
  Retries are explicit (``retries``, default :data:`DEFAULT_RETRIES`): a task
  that raises is re-run up to that many times (``Client.submit(retries=)``),
  and on a LocalCluster a task whose worker dies is re-run on another up to
  that many times (the scheduler's ``allowed-failures``; an external
  scheduler keeps its own setting, Dask's default 3). A group that fails on
  every try is reported once, with its group (:class:`GroupFailure`), and the
  other groups go on. Only the client writes results, and it receives one
  result per group, so a re-run task never writes a unit twice.

Fault injection for tests: ``SHBENCH_TEST_FAULT`` = ``delay=<seconds>``
makes each Dask task sleep that long before its group (so a test can kill the
worker that holds it); ``raise=<envmap>`` makes the tasks of that envmap's
groups raise. Each task's try appends a line to ``$SHBENCH_TEST_FAULT_LOG``
when that is set.
"""

from __future__ import annotations

import os
import time
import traceback
from dataclasses import dataclass

from ..errors import UserError

EXECUTORS = ("local", "dask")
DEFAULT_RETRIES = 2  # re-runs of a Dask task that raised or whose worker died (3 tries in all)
FAULT_ENV, FAULT_LOG_ENV = "SHBENCH_TEST_FAULT", "SHBENCH_TEST_FAULT_LOG"


@dataclass(frozen=True)
class GroupFailure:
    """A group whose computation raised: reported in results.json, not fatal."""

    scene: str
    envmap: str
    units: int
    error: str
    detail: str


def _failure(group, units, error: BaseException) -> GroupFailure:
    return GroupFailure(group.scene, group.envmap, len(units), f"{type(error).__name__}: {error}",
                        "".join(traceback.format_exception(type(error), error, error.__traceback__))[-4000:])


class LocalExecutor:
    """Groups one after another in this process."""

    name = "local"

    def describe(self) -> dict:
        return {"executor": "local"}

    def run(self, tasks, on_result, on_group_start=None, *, compute) -> list[GroupFailure]:
        """``compute(group, units, config)`` yields the group's unit results; each goes to ``on_result``."""
        failures = []
        for group, units, config in tasks:
            if on_group_start:
                on_group_start(group)
            try:
                for result in compute(group, units, config):
                    on_result(result)
            except UserError:
                raise
            except Exception as error:  # a deterministic failure of one group must not stop the others
                failures.append(_failure(group, units, error))
        return failures

    def close(self):
        pass


def _injected_fault(group) -> None:
    """``$SHBENCH_TEST_FAULT`` (tests only, see the module docstring): sleep or raise before the group."""
    fault = os.environ.get(FAULT_ENV, "")
    log = os.environ.get(FAULT_LOG_ENV)
    if log:
        with open(log, "a") as f:
            f.write(f"{os.getpid()} {group.scene} {group.envmap}\n")
    kind, _, value = fault.partition("=")
    if kind == "delay":
        time.sleep(float(value))
    elif kind == "raise" and value == group.envmap:
        raise RuntimeError(f"injected fault ({FAULT_ENV}) in group {group.label}")


def _compute_group_task(compute, group, units, config, cache_dir):
    """Runs on a Dask worker: the whole group, results returned (no shared filesystem needed)."""
    if cache_dir:
        os.environ.setdefault("SHBENCH_CACHE_DIR", cache_dir)
    _injected_fault(group)
    return list(compute(group, units, config))


class DaskExecutor:
    """Groups as tasks on a ``distributed`` cluster."""

    name = "dask"

    def __init__(self, scheduler: str | None = None, n_workers: int | None = None,
                 retries: int = DEFAULT_RETRIES):
        try:
            import dask
            from distributed import Client, LocalCluster
        except ImportError:
            raise UserError("--executor dask needs the 'distributed' package: pip install 'dask[distributed]' "
                            "(or pip install -e '.[dask]')") from None
        if retries < 0:
            raise UserError(f"retries must be >= 0, got {retries}")
        self.scheduler = scheduler
        self.cluster = None
        self.retries = retries
        try:
            if scheduler:
                self.client = Client(scheduler, timeout="30s")
            else:
                workers = n_workers or max(1, (os.cpu_count() or 2) // 2)
                threads = max(1, (os.cpu_count() or 2) // workers)
                # the scheduler runs in this process: how often a task may outlive its worker
                with dask.config.set({"distributed.scheduler.allowed-failures": retries}):
                    self.cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                                host="127.0.0.1", dashboard_address=None,
                                                worker_dashboard_address=None,
                                                env={"SHBENCH_THREADS": str(threads)})
                self.client = Client(self.cluster)
        except (OSError, TimeoutError) as error:
            raise UserError(f"cannot reach the Dask scheduler {scheduler or '(local cluster)'}: {error}") from None
        except ValueError as error:  # a malformed address: distributed parses it before connecting
            raise UserError(f"--scheduler {scheduler!r} is not a Dask address (tcp://HOST:PORT): {error}") from None

    def describe(self) -> dict:
        info = self.client.scheduler_info()
        return {"executor": "dask", "scheduler": self.scheduler or "LocalCluster",
                "workers": len(info.get("workers", {})), "retries": self.retries}

    def run(self, tasks, on_result, on_group_start=None, *, compute) -> list[GroupFailure]:
        """As :meth:`LocalExecutor.run`; ``compute`` must be importable by name on the workers."""
        from distributed import as_completed

        cache_dir = os.environ.get("SHBENCH_CACHE_DIR")
        futures = {}
        for group, units, config in tasks:
            # pure=False: the key must not be shared with another sweep's identical task
            future = self.client.submit(_compute_group_task, compute, group, units, config, cache_dir, pure=False,
                                        retries=self.retries,
                                        key=f"shbench-{group.scene}-{group.envmap}-{os.getpid()}-{id(units)}")
            futures[future] = (group, units)
            if on_group_start:
                on_group_start(group)
        failures = []
        for future in as_completed(futures):
            group, units = futures[future]
            try:
                results = future.result()
            except UserError:
                raise
            except Exception as error:
                failures.append(_failure(group, units, error))
                continue
            future.release()  # the cluster may drop the group's results: the client writes them now
            for result in results:
                on_result(result)
        return failures

    def close(self):
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def make_executor(name: str = "local", *, scheduler: str | None = None, n_workers: int | None = None,
                  retries: int = DEFAULT_RETRIES):
    if name not in EXECUTORS:
        raise UserError(f"unknown executor {name!r}; choose one of {', '.join(EXECUTORS)}")
    if name == "local":
        if scheduler:
            raise UserError("--scheduler needs --executor dask")
        return LocalExecutor()
    return DaskExecutor(scheduler, n_workers, retries)
