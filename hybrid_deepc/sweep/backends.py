"""Where a sweep's jobs run: in this process, one after another, or as Ray tasks.

A job is a picklable module-level function and its arguments; a backend runs
a batch of jobs and calls ``on_done(job, value)`` in this process as each one
finishes (in completion order). The functions catch their own errors (a
failing cell is a row); a worker that dies under a job (a crash, a kill, a
lost node) gives the value :class:`JobFailure`.

Ctrl-C (:class:`KeyboardInterrupt`) stops a batch: the Ray backend cancels
the jobs not finished and re-raises; the values already delivered stay
delivered.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from hybrid_deepc.extras import requires_extra

#: Seconds :meth:`RayBackend.run` waits for a result before looking again (Ctrl-C stays prompt).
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

    def run(self, jobs: Sequence[Job], on_done: OnDone) -> None:
        """Run every job, calling ``on_done(job, value)`` as each finishes."""

    def close(self) -> None:
        """Release what the backend holds (a local Ray instance is shut down)."""


class SerialBackend:
    """Every job in this process, in order: for debugging, and the reference of the Ray rows."""

    name = "serial"

    def run(self, jobs: Sequence[Job], on_done: OnDone) -> None:
        """Run the jobs one after another."""
        for job in jobs:
            on_done(job, job.function(*job.args))

    def close(self) -> None:
        """Nothing to release."""


class RayBackend:
    """Jobs as Ray tasks: one CPU each, every CPU of a node for a whole-node job.

    Parameters
    ----------
    address : str or None
        ``None`` starts a local Ray instance (shut down by :meth:`close`);
        ``"auto"`` or ``"ray://host:port"`` joins a running cluster.
    num_cpus : int or None
        CPUs of the local instance (default: all cores); on a cluster, at most
        this many jobs run at once.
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
        options: dict[str, Any] = {}
        if address is None:  # a cluster's own settings are not the sweep's to change
            options = {"num_cpus": num_cpus, "include_dashboard": False, "log_to_driver": False}
            if temp_dir is not None:
                options["_temp_dir"] = str(Path(temp_dir).resolve())
        ray.init(address=address, **options)
        nodes = [node for node in ray.nodes() if node.get("Alive")]
        cpus = [int(node.get("Resources", {}).get("CPU", 0)) for node in nodes]
        #: CPUs of the largest node: what a whole-node job reserves.
        self.node_cpus = max(cpus, default=1)
        total = int(ray.cluster_resources().get("CPU", 1))
        #: Jobs in flight at most.
        self.capacity = max(1, min(total, num_cpus) if num_cpus else total)
        # a job that crashes its worker is a failure, not retried: a cell runs once
        self._remote = ray.remote(max_retries=0)(_call)

    def run(self, jobs: Sequence[Job], on_done: OnDone) -> None:
        """Submit the jobs (at most :attr:`capacity` in flight), deliver them as they finish."""
        ray = self._ray
        queue = list(jobs)
        in_flight: dict[Any, Job] = {}
        try:
            while queue or in_flight:
                while queue and len(in_flight) < self.capacity:
                    job = queue.pop(0)
                    cpus = self.node_cpus if job.whole_node else 1
                    reference = self._remote.options(num_cpus=cpus).remote(job.function, job.args)
                    in_flight[reference] = job
                done, _ = ray.wait(list(in_flight), num_returns=1, timeout=POLL_S)
                for reference in done:
                    try:
                        value = ray.get(reference)
                    except ray.exceptions.RayError as failure:
                        value = JobFailure(f"{type(failure).__name__}: {failure}")
                    on_done(in_flight.pop(reference), value)
        except KeyboardInterrupt:
            for reference in in_flight:
                ray.cancel(reference, force=True)
            raise

    def close(self) -> None:
        """Disconnect (and stop the local instance this backend started)."""
        self._ray.shutdown()


def _call(function: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """The Ray task: ``function(*args)`` in a worker."""
    return function(*args)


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
