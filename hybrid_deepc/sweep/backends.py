"""Where a sweep's jobs run: in this process, one after another, or on Ray workers.

A job is a picklable module-level function and its arguments; a backend runs
a batch of jobs and calls ``on_done(job, value)`` in this process as each one
finishes (in completion order). The functions catch their own errors (a
failing cell is a row); a worker that dies under a job (a crash, a kill, a
lost node) gives the value :class:`JobFailure`.

The Ray backend keeps one long-lived worker (a Ray actor holding one CPU)
per CPU of the sweep, for the whole sweep: a worker imports the modules the
jobs need once, as soon as it starts (:meth:`RayBackend.prepare`), and keeps
them, with whatever they load, for every job it runs; a job pays neither a
process start nor the imports. A local Ray instance starts in a thread of
this process while the sweep goes on; a batch run with ``local_until_ready``
(the shared work) runs its jobs here until Ray is up.

Ctrl-C (:class:`KeyboardInterrupt`) stops a batch: the Ray backend stops the
workers of the jobs not finished and re-raises; the values already delivered
stay delivered.
"""

from __future__ import annotations

import importlib
import logging
import threading
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from hybrid_deepc.extras import requires_extra

#: Seconds the Ray backend waits for a result or its start before looking again (Ctrl-C
#: stays prompt).
POLL_S = 0.5


@dataclass(frozen=True)
class Job:
    """One function call of a batch.

    Attributes
    ----------
    function : callable
        A module-level function (Ray pickles it by reference).
    args : tuple
        Its positional arguments (picklable).
    whole_node : bool
        Reserve every CPU of a node (else one).
    """

    function: Callable[..., Any]
    args: tuple[Any, ...]
    whole_node: bool = False


@dataclass(frozen=True)
class JobFailure:
    """The value of a job whose worker failed under it (crashed, killed, lost with its node).

    Attributes
    ----------
    error : str
        What the backend says happened.
    """

    error: str


OnDone = Callable[[Job, Any], None]


class Backend(Protocol):
    """What the engine needs of a backend."""

    name: str

    def prepare(self, modules: Sequence[str]) -> None:
        """Import ``modules`` where the jobs will run, ahead of the jobs (a hint)."""

    def run(self, jobs: Sequence[Job], on_done: OnDone, local_until_ready: bool = False) -> None:
        """Run every job, calling ``on_done(job, value)`` as each finishes.

        ``local_until_ready``: while the backend is still starting, run jobs in
        this process rather than wait.
        """

    def close(self) -> None:
        """Release what the backend holds (a local Ray instance is shut down)."""


class SerialBackend:
    """Every job in this process, in order: for debugging, and the reference of the Ray rows."""

    name = "serial"

    def prepare(self, modules: Sequence[str]) -> None:
        """Nothing ahead: the first job imports what it needs, here."""

    def run(self, jobs: Sequence[Job], on_done: OnDone, local_until_ready: bool = False) -> None:
        """Run the jobs one after another."""
        for job in jobs:
            on_done(job, job.function(*job.args))

    def close(self) -> None:
        """Nothing to release."""


class Worker:
    """A long-lived Ray worker (an actor holding one CPU): its imports last across jobs."""

    def warm(self, modules: Sequence[str]) -> str:
        """Import ``modules`` (one that fails is left to the job that needs it); the node's id."""
        import ray

        for module in modules:
            try:
                importlib.import_module(module)
            except Exception:  # a hint: the job that needs the module reports the error
                continue
        return str(ray.get_runtime_context().get_node_id())

    def run(self, function: Callable[..., Any], args: tuple[Any, ...]) -> Any:
        """``function(*args)`` in this worker."""
        return function(*args)


@dataclass
class _Slot:
    """One worker of the pool: its handle, its node (once known) and whether a job runs on it."""

    actor: Any
    node_ref: Any
    node: str | None = None
    busy: bool = False


class RayBackend:
    """Jobs on a pool of long-lived Ray workers, one CPU each; a whole-node job has a node alone.

    A whole-node job waits until every worker of the sweep on some node is
    idle, runs on one of them, and no other job runs on that node until it
    ends (on a local instance the pool holds every CPU of the node, so
    nothing else of Ray runs there either).

    Parameters
    ----------
    address : str or None
        ``None`` starts a local Ray instance (shut down by :meth:`close`);
        ``"auto"`` or ``"ray://host:port"`` joins a running cluster.
    num_cpus : int or None
        CPUs of the local instance (default: all cores); on a cluster, at most
        this many workers.
    temp_dir : pathlib.Path or None
        Root of the local instance's session files (Ray's default ``/tmp/ray``);
        a short absolute path (Ray's sockets live under it).
    """

    name = "ray"

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        temp_dir: Path | None = None,
    ) -> None:
        with requires_extra("sweep", "hybrid-deepc sweep --backend ray"):
            import ray

        self._ray = ray
        self._local = address is None
        self._options: dict[str, Any] = {"address": address}
        if self._local:  # a cluster's own settings are not the sweep's to change
            self._options |= {"num_cpus": num_cpus, "include_dashboard": False}
            self._options |= {"log_to_driver": False}
            if temp_dir is not None:
                self._options["_temp_dir"] = str(Path(temp_dir).resolve())
        self._num_cpus = num_cpus
        self._modules: tuple[str, ...] = ()
        self._slots: list[_Slot] = []
        self._lock = threading.Lock()
        self._started = threading.Event()
        self._stop = threading.Event()
        self._failure: BaseException | None = None
        #: Workers: jobs in flight at most (known once started).
        self.capacity = 1
        self._host = threading.Thread(target=self._host_ray, name="ray-start", daemon=True)
        self._host.start()

    def _host_ray(self) -> None:
        """Start Ray and the pool, then live until :meth:`close`.

        Ray's local processes are tied to the thread that started them (they
        get a signal when it ends), so this thread stays until Ray is shut down.
        """
        ray = self._ray
        try:
            with _quiet_about_the_thread():
                ray.init(**self._options)
            total = int(ray.cluster_resources().get("CPU", 1))
            self.capacity = max(1, min(total, self._num_cpus) if self._num_cpus else total)
            # a job that crashes its worker is a failure, not retried: a cell runs once
            self._actor_class = ray.remote(num_cpus=1, max_restarts=0, max_task_retries=0)(Worker)
            with self._lock:
                self._slots = [self._new_slot() for _ in range(self.capacity)]
        except BaseException as failure:  # raised in the caller's thread by _pool
            self._failure = failure
        finally:
            self._started.set()
        self._stop.wait()

    def _new_slot(self) -> _Slot:
        """A new worker, told to import the modules known so far (call under the lock)."""
        actor = self._actor_class.remote()
        return _Slot(actor, actor.warm.remote(self._modules))

    def prepare(self, modules: Sequence[str]) -> None:
        """Have every worker import ``modules`` now (and every later worker as it starts)."""
        with self._lock:
            self._modules = tuple(modules)
            for slot in self._slots:
                slot.node_ref = slot.actor.warm.remote(self._modules)

    def _pool(self) -> list[_Slot]:
        """The workers, once Ray is up (Ray's start-up error raised here)."""
        while not self._started.wait(POLL_S):
            pass
        if self._failure is not None:
            raise self._failure
        return self._slots

    def _node(self, slot: _Slot) -> str:
        """The node ``slot``'s worker runs on (waits for its imports; ``""`` if it died).

        A dead worker's next job fails as any job on a dead worker does.
        """
        if slot.node is None:
            try:
                slot.node = str(self._ray.get(slot.node_ref))
            except self._ray.exceptions.RayError:
                slot.node = ""
        return slot.node

    def _free(self, job: Job, pool: list[_Slot], reserved: set[str]) -> _Slot | None:
        """An idle worker for ``job`` (on a node of idle workers for a whole-node job)."""
        idle = [slot for slot in pool if not slot.busy]
        if not job.whole_node:
            if not reserved:
                return idle[0] if idle else None
            return next((slot for slot in idle if self._node(slot) not in reserved), None)
        busy_nodes = {self._node(slot) for slot in pool if slot.busy} | reserved
        return next((slot for slot in idle if self._node(slot) not in busy_nodes), None)

    def run(self, jobs: Sequence[Job], on_done: OnDone, local_until_ready: bool = False) -> None:
        """Run the jobs on the pool (here while a local Ray starts, with ``local_until_ready``)."""
        ray = self._ray
        queue = deque(jobs)
        while local_until_ready and self._local and queue and not self._started.is_set():
            job = queue.popleft()
            on_done(job, job.function(*job.args))
        pool = self._pool()
        in_flight: dict[Any, tuple[Job, _Slot, str | None]] = {}
        reserved: set[str] = set()  # nodes of the whole-node jobs in flight
        try:
            while queue or in_flight:
                while queue and (slot := self._free(queue[0], pool, reserved)) is not None:
                    job = queue.popleft()
                    slot.busy = True
                    node = self._node(slot) if job.whole_node else None
                    if node is not None:
                        reserved.add(node)
                    in_flight[slot.actor.run.remote(job.function, job.args)] = (job, slot, node)
                done, _ = ray.wait(list(in_flight), num_returns=1, timeout=POLL_S)
                for reference in done:
                    job, slot, node = in_flight.pop(reference)
                    if node is not None:
                        reserved.discard(node)
                    slot.busy = False
                    try:
                        value = ray.get(reference)
                    except ray.exceptions.RayError as failure:
                        value = JobFailure(f"{type(failure).__name__}: {failure}")
                        if isinstance(failure, ray.exceptions.RayActorError):
                            with self._lock:  # the worker is gone: a new one takes its place
                                pool[pool.index(slot)] = self._new_slot()
                    on_done(job, value)
        except KeyboardInterrupt:
            for _, slot, _ in in_flight.values():
                ray.kill(slot.actor)
            raise

    def close(self) -> None:
        """Disconnect (and stop the local instance this backend started)."""
        self._started.wait()
        self._ray.shutdown()
        self._stop.set()
        self._host.join()


@contextmanager
def _quiet_about_the_thread() -> Iterator[None]:
    """Without Ray's warning that a thread other than the main one sets no SIGTERM handler.

    The default action of SIGTERM ends this process, and Ray's local
    processes with it, as they would end with the handler.
    """

    def not_the_note(record: logging.LogRecord) -> bool:
        return "SIGTERM handler is not set" not in record.getMessage()

    logger = logging.getLogger("ray._private.worker")
    logger.addFilter(not_the_note)
    try:
        yield
    finally:
        logger.removeFilter(not_the_note)


def make_backend(
    name: str,
    address: str | None = None,
    num_cpus: int | None = None,
    temp_dir: Path | None = None,
) -> Backend:
    """The backend called ``name`` (``"ray"`` or ``"serial"``)."""
    if name == "serial":
        return SerialBackend()
    return RayBackend(address, num_cpus, temp_dir)
