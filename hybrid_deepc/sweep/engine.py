"""A whole sweep: resolve the cells, skip the finished ones, make the shared work, run the rest.

:func:`run_sweep` is the Python API behind ``hybrid-deepc sweep``:

1. the cells of the spec (:meth:`~hybrid_deepc.sweep.grid.SweepSpec.cells`);
2. those with an ``ok`` row in the results folder are skipped (unless ``force``);
3. the shared work of the others, one item per fingerprint, stage by stage
   (in this process while a local Ray starts; the workers meanwhile import
   the cells' modules, :meth:`~hybrid_deepc.sweep.backends.Backend.prepare`);
4. the cells, each a job of the backend; each row is committed as it comes
   and the table rewritten. A cell whose shared work failed is an error row
   without running.

Ctrl-C stops the sweep whenever it comes: pending cells are cancelled (on
the serial backend the running one too), a row and the table being written
are finished first (:func:`interrupt_after_block`), the finished rows stay,
and the outcome says it was interrupted.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import signal
import socket
import sys
import threading
import time
import traceback
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from hybrid_deepc.extras import requires_extra
from hybrid_deepc.sweep.backends import Backend, Job, JobFailure
from hybrid_deepc.sweep.cells import CellCommand, ResolvedCommand, resolve
from hybrid_deepc.sweep.grid import Cell, SweepSpec
from hybrid_deepc.sweep.shared import SharedWork, produce, unique
from hybrid_deepc.sweep.store import ResultStore, Row, make_row
from hybrid_deepc.threads import single_blas_thread


@dataclass(frozen=True)
class PlannedCell:
    """A cell with its resolved command and the fingerprints of the shared work it needs."""

    cell: Cell
    resolved: ResolvedCommand
    shared: tuple[str, ...] = ()

    def options(self, store: ResultStore) -> tuple[str, ...]:
        """The command's options, with the output option pointed at the cell's own folder."""
        out_option = self.resolved.command.out_option
        if out_option is None:
            return self.resolved.options
        return (*self.resolved.options, out_option, str(store.cell_folder(self.cell).resolve()))


@dataclass
class SweepPlan:
    """What a sweep will do: the cells to run and skip, and the shared work by stage."""

    to_run: list[PlannedCell]
    skipped: list[Cell]
    shared: list[list[SharedWork]]


@dataclass
class SweepOutcome:
    """What a sweep did.

    Attributes
    ----------
    rows : list of dict
        The table: the rows of every cell of the sweep that has one, in cell order.
    ran : int
        Cells run now (ok or error).
    skipped : int
        Cells skipped as already finished.
    interrupted : bool
        Stopped by Ctrl-C before every cell ran.
    wall_s : float
        Seconds the sweep took.
    errors : list of str
        ``<cell>: <error>`` of every error row of the table.
    """

    rows: list[Row]
    ran: int
    skipped: int
    interrupted: bool = False
    wall_s: float = 0.0
    errors: list[str] = field(default_factory=list)


def plan_sweep(
    spec: SweepSpec,
    store: ResultStore,
    force: bool = False,
    commands: dict[str, CellCommand] | None = None,
) -> SweepPlan:
    """Resolve every cell, split finished from pending, and gather the shared work of the pending.

    Raises
    ------
    SweepError
        For a command that cannot be swept, or shared work that conflicts
        (:func:`~hybrid_deepc.sweep.shared.unique`).
    MissingExtraError
        When the command's extra is missing.
    """
    cells = spec.cells()
    resolved = resolve(spec.command, commands)
    shared_function = resolved.command.shared_function(resolved.feature)
    finished = set() if force else store.finished()
    to_run, skipped, works = [], [], []
    for cell in cells:
        if cell.key in finished:
            skipped.append(cell)
            continue
        cell_command = ResolvedCommand(
            resolved.name,
            resolved.words,
            cell.command[len(resolved.words) :],
            resolved.command,
        )
        needs = shared_function(cell_command.options)
        works += needs
        to_run.append(PlannedCell(cell, cell_command, tuple(work.key for work in needs)))
    return SweepPlan(to_run, skipped, unique(works))


def execute_cell(resolved: ResolvedCommand, cell: Cell, options: Sequence[str], cwd: str) -> Row:
    """Run one cell where this function is called (a Ray worker or this process); its row.

    Any exception of the command becomes an error row with its text, and so does
    options its parser refuses (its message); Ctrl-C is not caught. What the
    command writes to stderr is passed on after it.
    """
    os.chdir(cwd)
    start = time.perf_counter()
    messages = io.StringIO()
    try:
        with contextlib.redirect_stderr(messages), _threads(resolved.command.whole_node):
            function = resolved.command.cell_function(resolved.feature)
            metrics = function(options)
        error = ""
    except Exception as failure:
        metrics, error = None, error_text(failure)
    except SystemExit as exit_:  # the command's parser refused the options
        lines = messages.getvalue().strip().splitlines()
        metrics, error = None, lines[-1] if lines else f"exit status {exit_.code}"
    finally:
        sys.stderr.write(messages.getvalue())
    return make_row(cell, metrics, error, time.perf_counter() - start, socket.gethostname())


def _threads(whole_node: bool) -> contextlib.AbstractContextManager[object]:
    """BLAS and OpenMP on one thread for a one-CPU cell (as Ray runs it), unchanged for a node.

    The thread count changes the rounding of the linear algebra: with one
    thread on every backend, a deterministic cell gives the same row bit for bit.
    """
    if whole_node:
        return contextlib.nullcontext()
    return single_blas_thread(openmp=True)


def execute_shared(work: SharedWork, cwd: str) -> str:
    """Produce one shared item where this function is called; the error text, empty if none.

    On one BLAS thread, as a one-CPU cell: the product is the same bit for bit
    whichever process makes it (this one while Ray starts, or a worker).
    """
    os.chdir(cwd)
    try:
        with _threads(False):
            produce(work)
    except Exception as failure:
        return error_text(failure)
    return ""


def error_text(failure: Exception) -> str:
    """``Type: message`` of an exception, and where it was raised (the innermost frame)."""
    frames = traceback.extract_tb(failure.__traceback__)
    where = f" ({frames[-1].filename}:{frames[-1].lineno})" if frames else ""
    return f"{type(failure).__name__}: {failure}{where}"


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    backend: Backend,
    force: bool = False,
    progress: bool = True,
    commands: dict[str, CellCommand] | None = None,
) -> SweepOutcome:
    """Run the sweep ``spec`` into the results folder ``out`` on ``backend`` (see the module)."""
    start = time.perf_counter()
    store = ResultStore(out)
    plan = plan_sweep(spec, store, force, commands)
    store.write_spec(spec)
    cells = spec.cells()
    cwd = str(Path.cwd())
    failed: dict[str, str] = {}
    ran = 0
    interrupted = False
    bar = _progress_bar(len(plan.to_run), progress)

    def shared_done(job: Job, error: str | JobFailure) -> None:
        if isinstance(error, JobFailure):
            error = error.error
        if error:
            failed[job.args[0].key] = f"{job.args[0].description}: {error}"

    try:
        backend.prepare(sorted({planned.resolved.command.module for planned in plan.to_run}))
        for stage in plan.shared:
            bar.set_description(f"shared work ({len(stage)})")
            ready = [work for work in stage if not _blocked(work, plan.to_run, failed)]
            jobs = [Job(execute_shared, (work, cwd)) for work in ready]
            backend.run(jobs, shared_done, local_until_ready=True)
        bar.set_description("cells")
        runnable = []
        for planned in plan.to_run:
            broken = [failed[key] for key in planned.shared if key in failed]
            if broken:
                message = "shared work failed: " + "; ".join(broken)
                with interrupt_after_block():
                    store.commit(make_row(planned.cell, None, message, 0.0, socket.gethostname()))
                    ran += 1
                bar.update()
            else:
                runnable.append(planned)

        def cell_done(job: Job, row: Row | JobFailure) -> None:
            nonlocal ran
            if isinstance(row, JobFailure):
                row = make_row(job.args[1], None, row.error, math.nan, "")
            with interrupt_after_block():  # the row and the table written whole
                store.commit(row)
                store.write_table(cells)
                ran += 1
            bar.update()
            bar.set_postfix_str(f"{row['status']}: {job.args[1].label()}")

        jobs = [
            Job(
                execute_cell,
                (planned.resolved, planned.cell, planned.options(store), cwd),
                planned.resolved.command.whole_node,
            )
            for planned in runnable
        ]
        backend.run(jobs, cell_done)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        bar.close()
    with interrupt_after_block():
        rows = store.write_table(cells)
    errors = [f"{row['cell']}: {row['error']}" for row in rows if row["status"] != "ok"]
    return SweepOutcome(
        rows, ran, len(plan.skipped), interrupted, time.perf_counter() - start, errors
    )


@contextlib.contextmanager
def interrupt_after_block() -> Iterator[None]:
    """Ctrl-C held back while the block runs, and raised as it ends.

    A row and the table are written whole whenever Ctrl-C comes, and a
    KeyboardInterrupt never lands inside an import made there (the first table
    imports pyarrow): a module left half-imported would fail when the table
    is written again after the interruption. Only where Python's own Ctrl-C
    handler is in place (the main thread; a handler of the caller's is left alone).
    """
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield
        return
    received: list[int] = []
    signal.signal(signal.SIGINT, lambda number, frame: received.append(number))
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    if received:
        raise KeyboardInterrupt


def _blocked(work: SharedWork, cells: list[PlannedCell], failed: dict[str, str]) -> bool:
    """Whether a cell needing ``work`` needs failed work too (of an earlier stage: not made)."""
    return any(
        work.key in planned.shared and any(key in failed for key in planned.shared)
        for planned in cells
    )


def _progress_bar(total: int, enabled: bool) -> Any:
    """A tqdm bar over the cells to run (with its ETA), on stderr."""
    with requires_extra("sweep", "the sweep's progress bar"):
        from tqdm import tqdm

    return tqdm(total=total, unit="cell", disable=not enabled, dynamic_ncols=True)
