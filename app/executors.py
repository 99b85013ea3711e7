"""Where the embarrassingly parallel jobs run: local worker processes or a Ray cluster.

``rtff generate-data`` (one task per sample) and ``rtff evaluate`` (one task per trial) hand
their tasks to an :class:`Executor` built from an :class:`ExecutorConfig` (``--executor
local|ray``). A task is ``function(shared, item)``: ``shared`` is what every task needs (a
config, a template), sent once per worker (local) or put once in the object store (Ray), and
``item`` is the task's own input. A task's result depends only on its input, so which executor
ran it, and in which order tasks finished, changes nothing in the files a job writes.

Results come back to the calling process (the driver), which writes every output file: the
nodes of a cluster need the project installed, not the output folder.

Ray is imported only when the Ray executor is built (the ``cluster`` extra installs it).
Interrupting (Ctrl-C) or leaving :meth:`Executor.map_unordered` early cancels the tasks still
outstanding.
"""

from __future__ import annotations

import abc
import multiprocessing
import os
import signal
import socket
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import draccus

EXECUTORS = ("local", "ray")
RAY_EXTRA = "pip install 'rtff[cluster]'"

TaskFunction = Callable[[Any, Any], Any]
"""``function(shared, item) -> result``: a module-level function, so workers can import it."""
WorkerSetup = Callable[[int], None]
"""Called once in each local worker process with the number of workers."""


class ExecutorUnavailableError(ValueError):
    """The chosen executor cannot run here (Ray missing, or no cluster at the address)."""


class Executor(abc.ABC):
    """Runs one task per item and hands the results back as they finish."""

    @abc.abstractmethod
    def map_unordered(
        self, function: TaskFunction, shared: Any, items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        """Run ``function(shared, item)`` for every item.

        Args:
            function: the task (a module-level function).
            shared: what every task needs; sent once, not once per task.
            items: the tasks' inputs.

        Yields:
            ``(position in items, result)`` in the order the tasks finish. Closing the iterator
            early, or an exception (KeyboardInterrupt) while it runs, cancels the tasks still
            outstanding.
        """

    def imap(self, function: TaskFunction, shared: Any, items: Sequence[Any]) -> Iterator[Any]:
        """The results of :meth:`map_unordered` in the order of ``items``, as they come.

        Each result is yielded once it and every one before it are done (one that finished
        early waits for those).
        """
        early: dict[int, Any] = {}
        following = 0
        for position, result in self.map_unordered(function, shared, items):
            early[position] = result
            while following in early:
                yield early.pop(following)
                following += 1

    def map(self, function: TaskFunction, shared: Any, items: Sequence[Any]) -> list[Any]:
        """The results of :meth:`map_unordered` in the order of ``items``."""
        results: list[Any] = [None] * len(items)
        for position, result in self.map_unordered(function, shared, items):
            results[position] = result
        return results

    @abc.abstractmethod
    def describe(self) -> dict:
        """What ran the tasks (JSON-ready), for a job's provenance."""

    def close(self) -> None:  # noqa: B027 (an executor without resources has nothing to close)
        """Release the workers (a local Ray instance this executor started is shut down)."""

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()


@dataclass(frozen=True)
class ExecutorConfig(draccus.ChoiceRegistry):
    """Base of the executor choices; ``type`` names the registered kind (:data:`EXECUTORS`)."""

    def build(
        self, start_method: str = "spawn", worker_setup: WorkerSetup | None = None
    ) -> Executor:
        """The executor this config describes.

        Args:
            start_method: how local worker processes start (``fork`` is cheaper; ``spawn`` is
                safe once torch or threads are in use). Ray starts its own workers.
            worker_setup: called once in each local worker process with the number of workers
                (e.g. to share the cores between torch's threads); Ray gives each task one CPU
                and sets ``OMP_NUM_THREADS`` to it itself.
        """
        raise NotImplementedError(f"{type(self).__name__} does not implement build()")


@ExecutorConfig.register_subclass("local")
@dataclass(frozen=True)
class LocalExecutorConfig(ExecutorConfig):
    """Worker processes on this machine (one: the tasks run in the calling process).

    Attributes:
        workers: worker processes.
    """

    workers: int = 1

    def __post_init__(self) -> None:
        if self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")

    def build(  # noqa: D102
        self, start_method: str = "spawn", worker_setup: WorkerSetup | None = None
    ) -> Executor:
        return LocalExecutor(self.workers, start_method, worker_setup)


@ExecutorConfig.register_subclass("ray")
@dataclass(frozen=True)
class RayExecutorConfig(ExecutorConfig):
    """Tasks on a Ray cluster, one CPU each.

    Attributes:
        address: ``auto`` (the cluster ``ray start`` made on this node), ``HOST:PORT`` of a
            cluster's head, or None: start a local Ray instance (and shut it down at the end).
            A Ray already initialised in this process is used as it is.
        workers: CPUs of the local instance (None: every core of this machine); a cluster at
            an address brings its own.
        max_retries: times a task is re-run when its worker dies (a task's own exception is
            not retried: it would fail again).
    """

    address: str | None = None
    workers: int | None = None
    max_retries: int = 3

    def __post_init__(self) -> None:
        if self.workers is not None and self.workers < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        if self.max_retries < 0:
            raise ValueError(f"max_retries must be >= 0, got {self.max_retries}")
        if self.address is not None and not self.address.strip():
            raise ValueError("address must be 'auto' or HOST:PORT, got an empty string")
        if self.address is not None and self.workers is not None:
            raise ValueError(
                "workers sizes a local Ray instance; the cluster at an address brings its own "
                "CPUs: leave --workers out with --ray-address"
            )

    def build(  # noqa: D102
        self, start_method: str = "spawn", worker_setup: WorkerSetup | None = None
    ) -> Executor:
        return RayExecutor(self)


_LOCAL: dict = {}


def _init_local_worker(
    function: TaskFunction, shared: Any, worker_setup: WorkerSetup | None, workers: int
) -> None:
    # Ctrl-C reaches the whole process group: the parent alone handles it and ends the pool.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _LOCAL["function"], _LOCAL["shared"] = function, shared
    if worker_setup is not None:
        worker_setup(workers)


def _run_local_task(numbered: tuple[int, Any]) -> tuple[int, Any]:
    position, item = numbered
    return position, _LOCAL["function"](_LOCAL["shared"], item)


class LocalExecutor(Executor):
    """A pool of worker processes on this machine, or this process alone for one worker.

    Args:
        workers: worker processes.
        start_method: ``fork`` or ``spawn`` (fork falls back to spawn where it is missing).
        worker_setup: called in each worker process with ``workers``.
    """

    def __init__(
        self, workers: int = 1, start_method: str = "spawn", worker_setup: WorkerSetup | None = None
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers must be >= 1, got {workers}")
        if start_method not in ("fork", "spawn"):
            raise ValueError(f"start_method must be fork or spawn, got {start_method!r}")
        self.workers = workers
        available = multiprocessing.get_all_start_methods()
        self.start_method = start_method if start_method in available else "spawn"
        self.worker_setup = worker_setup

    def map_unordered(  # noqa: D102
        self, function: TaskFunction, shared: Any, items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        if self.workers == 1 or len(items) <= 1:
            for position, item in enumerate(items):
                yield position, function(shared, item)
            return
        context = multiprocessing.get_context(self.start_method)
        pool = context.Pool(
            min(self.workers, len(items)),
            _init_local_worker,
            (function, shared, self.worker_setup, self.workers),
        )
        try:
            yield from pool.imap_unordered(_run_local_task, enumerate(items), chunksize=1)
            pool.close()
        finally:
            pool.terminate()
            pool.join()

    def describe(self) -> dict:  # noqa: D102
        return {"type": "local", "workers": self.workers}


def _run_ray_task(function: TaskFunction, shared: Any, item: Any) -> Any:
    return function(shared, item)


class RayExecutor(Executor):
    """Tasks on a Ray cluster (or a local Ray instance), one CPU and one item each.

    At most twice the cluster's CPUs are in flight at once, so results do not pile up in the
    object store and an interrupt has few tasks to cancel.

    Attributes:
        cpus: the cluster's CPUs.
        cancelled: the object refs of the tasks the last :meth:`map_unordered` cancelled
            (empty when it ran to the end).

    Raises:
        ExecutorUnavailableError: Ray is not installed, or no cluster answers at the address.
    """

    def __init__(self, config: RayExecutorConfig) -> None:
        try:
            import ray
        except ImportError as error:
            raise ExecutorUnavailableError(
                f"--executor ray needs Ray, which is not installed: {RAY_EXTRA}"
            ) from error
        if config.address is not None:
            _check_reachable(config.address)
        self.config = config
        self._ray = ray
        self._started = not ray.is_initialized()
        if self._started:
            self._init(ray, config)
        self.cpus = int(ray.cluster_resources().get("CPU", 1))
        self.cancelled: list = []

    @staticmethod
    def _init(ray, config: RayExecutorConfig) -> None:
        options = {"include_dashboard": False, "log_to_driver": False, "logging_level": "warning"}
        if config.address is None:
            ray.init(num_cpus=config.workers or os.cpu_count() or 1, **options)
            return
        try:
            ray.init(address=config.address, **options)
        except (ConnectionError, RuntimeError) as error:
            reason = str(error).splitlines()[0] if str(error) else type(error).__name__
            raise ExecutorUnavailableError(
                f"--ray-address {config.address}: no Ray cluster answers ({reason}); start one "
                "with `ray start --head` or leave --ray-address out for a local instance"
            ) from error

    def map_unordered(  # noqa: D102
        self, function: TaskFunction, shared: Any, items: Sequence[Any]
    ) -> Iterator[tuple[int, Any]]:
        ray = self._ray
        task = ray.remote(num_cpus=1, max_retries=self.config.max_retries)(_run_ray_task)
        shared_ref = ray.put(shared)
        waiting = iter(enumerate(items))
        pending: dict = {}

        def submit() -> None:
            while len(pending) < 2 * self.cpus:
                numbered = next(waiting, None)
                if numbered is None:
                    return
                pending[task.remote(function, shared_ref, numbered[1])] = numbered[0]

        try:
            submit()
            while pending:
                done, _ = ray.wait(list(pending), num_returns=1)
                position = pending.pop(done[0])
                result = ray.get(done[0])
                submit()
                yield position, result
        finally:
            self.cancelled = list(pending)
            for ref in self.cancelled:
                # force: a running task is ended with its worker (Ray starts another); without
                # it, a task in native code or a sleep runs on to its end, holding its CPU.
                ray.cancel(ref, force=True)

    def describe(self) -> dict:  # noqa: D102
        return {
            "type": "ray",
            "address": self.config.address,
            "cluster_cpus": self.cpus,
            "ray": self._ray.__version__,
        }

    def close(self) -> None:  # noqa: D102
        if self._started and self._ray.is_initialized():
            self._ray.shutdown()


def _check_reachable(address: str, timeout_s: float = 5.0) -> None:
    """Refuse a HOST:PORT where nothing listens (Ray itself would retry for a minute or more)."""
    host, _, port = address.rpartition(":")
    if address == "auto" or "://" in address or not host or not port.isdigit():
        return
    try:
        socket.create_connection((host, int(port)), timeout=timeout_s).close()
    except OSError as error:
        raise ExecutorUnavailableError(
            f"--ray-address {address}: nothing answers there ({error}); start the cluster's "
            "head with `ray start --head --port PORT`, or leave --ray-address out for a local "
            "instance"
        ) from error


def add_executor_arguments(parser) -> None:
    """The ``--executor`` and ``--ray-address`` flags of a command that fans out tasks."""
    parser.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help="where the tasks run: local worker processes (--workers of them), or Ray: a "
        "local Ray instance sized to --workers (default: every core), or the cluster at "
        f"--ray-address ({RAY_EXTRA})",
    )
    parser.add_argument(
        "--ray-address",
        metavar="auto|HOST:PORT",
        help="--executor ray: the cluster to join (auto: the one `ray start` made on this node)",
    )


def executor_of_arguments(args, configured_workers: int) -> ExecutorConfig:
    """The executor of a command's ``--executor``, ``--workers`` and ``--ray-address``.

    Local workers are the resolved config's (``--workers``, ``--config`` or ``--set``); a Ray
    instance takes ``--workers`` alone, its default being every core.

    Raises:
        ValueError: ``--ray-address`` without ``--executor ray``.
    """
    workers = configured_workers if args.executor == "local" else args.workers
    return executor_config_of(args.executor, workers, args.ray_address)


def executor_config_of(
    executor: str, workers: int | None, ray_address: str | None
) -> ExecutorConfig:
    """The executor config of ``--executor``, ``--workers`` and ``--ray-address``.

    Raises:
        ValueError: ``--ray-address`` without ``--executor ray``.
    """
    if ray_address is not None and executor != "ray":
        raise ValueError("--ray-address joins a Ray cluster: pass --executor ray with it")
    if executor == "ray":
        return RayExecutorConfig(address=ray_address, workers=workers)
    return LocalExecutorConfig(workers=workers or 1)
