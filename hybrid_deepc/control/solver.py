"""Solve a compiled hybrid MPC with any backend: parameters in, named signals out.

>>> solver = MPCSolver(compile_problem(mpc), "osqp", eps_abs=1e-6)
>>> solver.set(z0=[1.2, 0.0], z_ref=reference)
>>> solution = solver.solve(schedule=["flight"] * 5 + ["ground"] * 15)
>>> solution.status, solution["u"]          # SolveStatus, array (horizon, 1)

Two forms:

* ``"sparse"``: the compiled sparse QP; the backend is set up once and every
  solve only updates ``q``, ``l``, ``u`` (warm-started), whatever the schedule.
* ``"condensed"``: equalities eliminated per schedule
  (:mod:`hybrid_deepc.compile.condensed`); one cached condensation and one set-up
  backend per distinct schedule, vectors updated in between. The fast path for
  dense active-set solvers (DAQP).

``form="auto"`` takes the backend's preferred form (dense backends: condensed).
A solve never raises for a failed or infeasible QP: the solution's ``status``
says so and it carries no values.

The per-step path: :meth:`MPCSolver.set` writes exactly shaped float arrays
as they are (anything else is checked and converted); :meth:`MPCSolver.solve`
looks the schedule up (an encoded ``int64`` schedule already seen skips its
checks; least recently used schedules are evicted) and runs the schedule's
:class:`~hybrid_deepc.control.plan.StepPlan`: one product of a map folded
into the backend's own variable and row order
(:meth:`QPBackend.layout <hybrid_deepc.backends.QPBackend.layout>`) into a
buffer the backend reads, one finiteness reduction of it (which catches a
non-finite value written by :meth:`~MPCSolver.set` or through a
:meth:`~MPCSolver.parameter_view` and names it; ``l <= u`` holds by
construction), then the backend's update and solve without its own checks
(the first vectors of every schedule go through them, at setup or in a
checked update); in the condensed form all of it is one backend call
(:meth:`QPBackend.solve_affine <hybrid_deepc.backends.QPBackend.solve_affine>`,
for DAQP one function). Values are expanded when read: in the condensed form
``x = T w + t0 + T_theta theta`` on first access, a signal read by name
only its own rows.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.backends import BackendError, QPBackend, QPSolution, SolveStatus, make_backend
from hybrid_deepc.backends.cache import PatternCache
from hybrid_deepc.backends.certificates import certifies_infeasibility
from hybrid_deepc.backends.checks import check_matrix, check_symmetric_convex
from hybrid_deepc.backends.residuals import ObjectiveFrame
from hybrid_deepc.compile.condensed import CondensedQP, Condenser
from hybrid_deepc.compile.sparse import Block, CompiledQP, ParameterError, VectorMap
from hybrid_deepc.control.plan import StepPlan
from hybrid_deepc.control.readout import SignalReadout
from hybrid_deepc.predictors.affine import AffinePredictor

Form = Literal["auto", "sparse", "condensed"]


class CacheThrashWarning(RuntimeWarning):
    """Schedules are evicted from :class:`MPCSolver`'s cache as fast as it fills."""


_FLOAT64, _INT64 = np.dtype(np.float64), np.dtype(np.int64)

#: Tolerance (relative to the bound scale) for the post-solve checks of the
#: eliminated equalities and fixed rows in the condensed form.
CONDENSED_CHECK_TOL = 1e-6


def _checked_row_failure(
    raw: QPSolution, condensed: CondensedQP, expanded: FloatArray, theta: FloatArray
) -> QPSolution:
    """The failure of a condensed solve whose point violates a row the condensed QP cannot enforce.

    ``primal_infeasible`` only when the Farkas certificate of that row
    (:meth:`CondensedQP.infeasibility_certificate`) passes the check every
    backend's certificate passes
    (:func:`~hybrid_deepc.backends.certificates.certifies_infeasibility`), on
    the sparse QP's rows; else ``numerical_error`` (``info["reported"]`` the
    verdict, ``info["certificate"]`` the measures), as for a backend.
    """
    y, A, l, u = condensed.infeasibility_certificate(expanded, theta)
    proved, measures = certifies_infeasibility(y, sp.csc_matrix(A), l, u)
    reason = "a row the condensed QP cannot enforce is violated"
    if proved:
        failed = QPSolution.failed(
            SolveStatus.PRIMAL_INFEASIBLE, raw.iterations, raw.solver_time, reason=reason
        )
    else:
        failed = QPSolution.failed(
            SolveStatus.NUMERICAL_ERROR,
            raw.iterations,
            raw.solver_time,
            reason=reason,
            reported=SolveStatus.PRIMAL_INFEASIBLE.value,
            certificate=measures,
        )
    failed.call_time = raw.call_time
    return failed


@dataclass(frozen=True)
class _Scheduled:
    """What the solves under one schedule need: its plan, backend and condensation.

    ``key`` tells the backend which schedule's vectors it gets
    (:meth:`QPBackend.update_vectors <hybrid_deepc.backends.QPBackend.update_vectors>`);
    ``readouts`` keeps the signals read by name under this schedule
    (:class:`~hybrid_deepc.control.readout.SignalReadout`).
    """

    plan: StepPlan
    backend: QPBackend
    condensed: CondensedQP | None
    key: int
    readouts: dict[str, SignalReadout] = field(default_factory=dict)


class MPCSolution:
    """Result of :meth:`MPCSolver.solve`.

    The decision vector is computed when read: in the condensed form
    :attr:`x` expands the solver's ``w`` on first access, and a signal read
    by name before that (``solution["u"]``) comes straight from the solver's
    own vector through its schedule's
    :class:`~hybrid_deepc.control.readout.SignalReadout` (made on the first
    read of that signal under that schedule).

    Its ``status``, ``iterations``, ``solver_time`` and ``call_time`` are the
    backend's (``raw``'s).

    Attributes
    ----------
    total_time : float
        Wall time of the whole solve call (s): parameter update, vectors,
        backend update and solve (values are expanded when read, outside it).
    schedule : numpy.ndarray of int
        The encoded mode schedule.
    raw : QPSolution
        The backend's result, on the QP it was given (scaled, and condensed in
        the condensed form).
    found : bool
        True when the QP was solved.
    """

    __slots__ = (
        "_compiled",
        "_condensed",
        "_duals",
        "_expanded",
        "_objective",
        "_readouts",
        "_theta",
        "_x",
        "found",
        "raw",
        "schedule",
        "total_time",
    )

    def __init__(
        self,
        raw: QPSolution,
        total_time: float,
        schedule: IntArray,
        compiled: CompiledQP,
        theta: FloatArray,
        condensed: CondensedQP | None = None,
        expanded: FloatArray | None = None,
        readouts: dict[str, SignalReadout] | None = None,
    ) -> None:
        self.raw = raw
        self.found = raw.found
        self.total_time = total_time
        self.schedule = schedule
        self._compiled = compiled
        self._theta = theta
        self._condensed = condensed
        self._expanded = expanded
        self._readouts = {} if readouts is None else readouts
        self._x: FloatArray | _Unread | None = _UNREAD
        self._objective: float | None = None
        self._duals: FloatArray | _Unread | None = _UNREAD

    def __repr__(self) -> str:
        return (
            f"MPCSolution(status={self.status!r}, iterations={self.iterations!r}, "
            f"solver_time={self.solver_time!r}, total_time={self.total_time!r}, "
            f"form={self.form!r})"
        )

    @property
    def status(self) -> SolveStatus:
        """The solve's status (the backend's, or a failure the solver found after it)."""
        return self.raw.status

    @property
    def iterations(self) -> int:
        """Solver iterations (-1 when the solver does not report them)."""
        return self.raw.iterations

    @property
    def solver_time(self) -> float:
        """The solver's own reported time (s)."""
        return self.raw.solver_time

    @property
    def call_time(self) -> float:
        """Wall time (s) inside the solver library's calls of this solve's update and solve.

        :attr:`QPSolution.call_time <hybrid_deepc.backends.QPSolution>`.
        """
        return self.raw.call_time

    @property
    def duals(self) -> FloatArray | None:
        """Multipliers of the compiled QP's rows, shape ``(m,)``, in the signals' units.

        OSQP's sign convention (``P x + q + A' y = 0``, positive at an active
        upper bound) for the unscaled QP. Sparse form only: ``None`` in the
        condensed form (its backend's multipliers, in ``raw.y``, are those of
        the condensed rows), when not found, or when the backend reports none.
        """
        if isinstance(self._duals, _Unread):
            if self.x is None or self.form != "sparse" or self.raw.y is None:
                self._duals = None
            else:
                self._duals = self._compiled.unscale_duals(self.raw.y)
        return self._duals

    @property
    def form(self) -> Literal["sparse", "condensed"]:
        """``"sparse"`` or ``"condensed"``: the form that solved it.

        A schedule condensing in the background is solved on the sparse form
        (see :class:`MPCSolver`).
        """
        return "sparse" if self._condensed is None else "condensed"

    @property
    def x(self) -> FloatArray | None:
        """Full decision vector, shape ``(n,)``, in the signals' units; ``None`` unless ``found``.

        Unscaled from the compiled QP's variables
        (:meth:`CompiledQP.unscale <hybrid_deepc.compile.CompiledQP.unscale>`);
        computed on first access.
        """
        if isinstance(self._x, _Unread):
            self._x = self._expand()
        return self._x

    def _expand(self) -> FloatArray | None:
        scaled = self._expanded
        if scaled is None:
            w = self.raw.x if self.raw.found else None
            if w is None:
                return None
            scaled = w if self._condensed is None else self._condensed.expand(w, self._theta)
        return self._compiled.unscale(scaled)

    @property
    def objective(self) -> float:
        """Full cost including the parameter-only constant (NaN if not found).

        Computed on first access, outside the timed solve.
        """
        if self._objective is None:
            x = self.x
            self._objective = (
                float("nan") if x is None else self._compiled.objective(x, self._theta)
            )
        return self._objective

    def __getitem__(self, name: str) -> FloatArray:
        """Values of signal ``name``, shape ``(steps, dim)``."""
        if type(self._x) is not np.ndarray and self._expanded is None:
            raw = self.raw
            readout = self._readouts.get(name)
            if readout is not None and self.found and readout.index is raw.x_index:
                return readout.values(raw.native_x, self._theta)  # type: ignore[arg-type]
        return self._value(name)

    def _value(self, name: str) -> FloatArray:
        """:meth:`__getitem__` on first sight of ``name`` under this schedule, or from ``x``."""
        if not self.found:
            raise KeyError(f"no values: the solve ended with status '{self.status}'")
        block = self._compiled.variables.get(name)
        if block is None:
            raise KeyError(f"unknown signal '{name}'; signals: {sorted(self._compiled.variables)}")
        if type(self._x) is np.ndarray or self._expanded is not None:
            return self.x[block.indices].reshape(block.shape)  # type: ignore[index]
        raw = self.raw
        readout = self._readouts[name] = SignalReadout(
            self._compiled, self._condensed, block, raw.x_index
        )
        return readout.values(raw.native_x, self._theta)  # type: ignore[arg-type]

    def values(self) -> dict[str, FloatArray]:
        """All signals by name, each ``(steps, dim)``."""
        if self.x is None:
            return {}
        return self._compiled.unpack(self.x)


class _Unread:
    """Marks a lazily computed value of :class:`MPCSolution` not computed yet."""


_UNREAD = _Unread()


class MPCSolver:
    """A compiled problem bound to one solver backend.

    Parameters
    ----------
    compiled : CompiledQP
        From :func:`~hybrid_deepc.compile.compile_problem`.
    solver : str or QPBackend
        Backend name (see :func:`hybrid_deepc.backends.available_backends`) or instance.
    form : {"auto", "sparse", "condensed"}
    max_cached_schedules : int
        How many schedules keep their vector map (and, in the condensed form,
        their condensation and backend), least recently used evicted. Each
        eviction is counted (:attr:`evictions`); a :class:`CacheThrashWarning`
        says each time a whole cache's worth of evicted schedules has come
        back and been set up again (a loop that cycles through more
        schedules than the cache holds).
    new_schedules : {"wait", "background"}
        Condensed form: what a solve does with a schedule that was neither
        prepared nor seen. ``"wait"`` condenses it and sets its backend up
        first (milliseconds). ``"background"`` solves it on the sparse form
        (one shared sparse backend of the same solver) while a worker thread
        condenses it and sets it up; the solves after that use it
        (:attr:`MPCSolution.form` says which form solved). Needs a solver name.
    **settings
        Passed to the backend (solver settings, names as the solver spells them).
    """

    def __init__(
        self,
        compiled: CompiledQP,
        solver: str | QPBackend = "osqp",
        form: Form = "auto",
        max_cached_schedules: int = 128,
        new_schedules: Literal["wait", "background"] = "wait",
        **settings: Any,
    ) -> None:
        if form not in ("auto", "sparse", "condensed"):
            raise BackendError(f"form must be 'auto', 'sparse' or 'condensed', got {form!r}")
        if new_schedules not in ("wait", "background"):
            raise BackendError(
                f"new_schedules must be 'wait' or 'background', got {new_schedules!r}"
            )
        if new_schedules == "background" and isinstance(solver, QPBackend):
            raise BackendError(
                "new_schedules='background' sets backends up in a worker thread: pass the "
                f"solver name '{solver.name}' (and its settings) instead of a backend instance"
            )
        self.compiled = compiled
        self._solver_name = solver if isinstance(solver, str) else solver.name
        self._given_instance = isinstance(solver, QPBackend)
        self._settings = settings
        prototype = solver if isinstance(solver, QPBackend) else make_backend(solver, **settings)
        if form == "auto":
            form = "condensed" if prototype.form == "dense" else "sparse"
        self.form: Literal["sparse", "condensed"] = form
        self._prototype: QPBackend | None = prototype
        self._sparse_backend: QPBackend | None = None
        self._cache: PatternCache[_Scheduled] = PatternCache(max_cached_schedules)
        self._keys = 0
        self._condenser: Condenser | None = None
        self._background = new_schedules == "background" and form == "condensed"
        self._worker: ThreadPoolExecutor | None = None
        self._pending: dict[bytes, Future[_Scheduled]] = {}
        self._sparse_entries: PatternCache[_Scheduled] = PatternCache(max_cached_schedules)
        self._schedule_shape = (compiled.horizon,)
        self.theta = np.zeros(compiled.n_theta)
        self._views = {
            name: self.theta[block.indices].reshape(block.shape)
            for name, block in compiled.parameters.items()
        }
        self._unset = set(compiled.parameters)
        self.solves = 0
        # the reported objective of a checked solve (its residual check's scale)
        unit = 1.0 if compiled.scaling is None else compiled.scaling.cost
        self._objective_frame = ObjectiveFrame(unit, self._objective_offset)
        self._framed: CondensedQP | None = None

    @property
    def solver_name(self) -> str:
        """Name of the backend."""
        return self._solver_name

    @property
    def setup_calls(self) -> int:
        """Total number of backend setups so far (all cached schedules together)."""
        backends = {id(entry.backend): entry.backend for entry in self._cache.values()}
        if self._sparse_backend is not None:
            backends[id(self._sparse_backend)] = self._sparse_backend
        return sum(backend.setup_calls for backend in backends.values())

    def _new_backend(self) -> QPBackend:
        if self._prototype is not None:
            backend, self._prototype = self._prototype, None
            return backend
        if self._given_instance:
            raise BackendError(
                f"the condensed form needs one backend per schedule: pass the solver name "
                f"'{self._solver_name}' (and its settings) instead of a backend instance"
            )
        return make_backend(self._solver_name, **self._settings)

    def _set_up(
        self,
        P: sp.spmatrix | FloatArray,
        q: FloatArray,
        A: sp.spmatrix | FloatArray,
        l: FloatArray,
        u: FloatArray,
        convex: bool = False,
    ) -> QPBackend:
        """A new backend set up with this problem; on failure the backend is kept for the next."""
        backend = self._new_backend()
        try:
            backend.setup(P, q, A, l, u, convex=convex)
        except BaseException:
            if self._prototype is None:
                self._prototype = backend
            raise
        return backend

    # -- parameters --------------------------------------------------------------------

    def set(self, values: Mapping[str, ArrayLike] | None = None, **kwargs: ArrayLike) -> None:
        """Set parameter values by name (``solver.set(z0=..., ref=...)`` or a mapping).

        A float64 array of exactly the parameter's shape ``(steps, dim)`` is
        written as it is (the per-step fast path); its finiteness is checked
        with everything else in the next solve's one reduction over the
        vectors, which raises :class:`ParameterError` naming the parameter,
        step and channel (as for a :meth:`parameter_view` write). Any other
        value (lists, scalars, other shapes or types) is checked here, shape
        and finiteness, and converted.

        Raises
        ------
        ParameterError
            On an unknown name, a wrong shape, or NaN/inf in a value that is
            checked here; then no value of the call is stored (the solver is
            as it was).
        """
        items = (dict(values or {}) | kwargs) if kwargs else (values or {})
        views = self._views
        saved = self.theta.copy()  # put back if a check fails
        for name, value in items.items():
            view = views.get(name)
            if (
                view is not None
                and type(value) is np.ndarray
                and (value.dtype is _FLOAT64 or value.dtype == _FLOAT64)
                and value.shape == view.shape
            ):
                view[...] = value
                continue
            try:
                indices = self._block(name).indices
                self.theta[indices] = self.compiled.check_parameter(name, value)
            except BaseException:
                self.theta[...] = saved
                raise
        if self._unset:
            self._unset.difference_update(items)

    def _block(self, name: str) -> Block:
        """The block of parameter ``name``; a :class:`ParameterError` for an unknown name."""
        block = self.compiled.parameters.get(name)
        if block is None:
            raise ParameterError(
                f"unknown parameter '{name}'; parameters: {sorted(self.compiled.parameters)}"
            )
        return block

    def parameter_view(self, name: str) -> FloatArray:
        """Writable view, shape ``(steps, dim)``, of parameter ``name`` in the parameter vector.

        Writing into the view sets the parameter for the next solve without the
        checks of :meth:`set`: the fast path for loops that validate their data
        once, such as an estimator's sliding window. A non-finite value written
        there makes the next solve raise :class:`ParameterError` (naming it)
        before anything reaches the solver. The view stays valid for the life
        of the solver.

        Raises
        ------
        ParameterError
            On an unknown name.
        """
        block = self._block(name)
        self._unset.discard(name)
        return self.theta[block.indices].reshape(block.shape)

    # -- predictors ----------------------------------------------------------------------

    def update_predictor(self, block: str, predictor: AffinePredictor) -> None:
        """Replace the predictor of data block ``block`` without recompiling.

        The compiled QP's block rows take the new values
        (:meth:`CompiledQP.with_predictor <hybrid_deepc.compile.CompiledQP.with_predictor>`:
        the history term and the offset reach the vector maps, ``G_future``
        the values of ``A`` on its fixed pattern). Then every schedule kept
        follows. Sparse form: the backend gets the new ``A``
        (:meth:`QPBackend.update_matrix <hybrid_deepc.backends.QPBackend.update_matrix>`:
        OSQP and PIQP in place, the others set up again) and each kept
        schedule a new plan from its new vector map. Condensed form: each kept
        (prepared or seen) schedule is condensed again, by the rank-``r``
        correction of its first condensation
        (:meth:`Condenser.recondense <hybrid_deepc.compile.condensed.Condenser.recondense>`),
        and a new backend set up like its old one
        (:meth:`QPBackend.setup_like <hybrid_deepc.backends.QPBackend.setup_like>`)
        before the call returns; with ``new_schedules="background"``
        the call returns once the shared sparse stand-in has the new ``A``,
        and the worker thread condenses every kept or pending schedule again
        while the solves of those schedules run on the sparse form (as for a
        new schedule; :meth:`wait_for_schedules` waits for them). Warm starts
        survive where the backend keeps them (OSQP).

        The backends get their first vectors from the current parameter
        values (as :meth:`prepare` does).

        Parameters
        ----------
        block : str
            Name of a block declared with
            :meth:`~hybrid_deepc.model.HybridMPC.data_dynamics`.
        predictor : AffinePredictor
            Same ``m, p, t_ini, horizon`` as the block's; zero wherever the
            compiled structure is (a dense ``G`` for the Hankel predictors,
            the diagonal blocks for a :class:`~hybrid_deepc.predictors.StaticLaw`).

        Raises
        ------
        PredictorError
            On an unknown block, a predictor of another layout or shape, with
            a non-finite entry or outside the structure (naming the block and
            the shape or entry).
        ParameterError
            When the current parameter values hold a non-finite value.

        Any raise leaves the solver as it was.
        """
        compiled = self.compiled.with_predictor(block, predictor)
        stale = [np.frombuffer(key, dtype=np.int64).copy() for key in self._pending]
        if not self._background:
            for codes, future in zip(stale, list(self._pending.values()), strict=True):
                self._store(codes, future.result())  # condensed from the old QP: redone below
            stale = []
        condenser = None
        if self.form == "condensed":
            self._checked_condenser()  # P is the updated QP's too
            condenser = Condenser(compiled)
        condensed: list[tuple[IntArray, _Scheduled]] = []
        if condenser is not None and not self._background:
            kept_entries = self._cache.items()
            # every schedule's correction at once (one batched call per step of it)
            corrected = iter(
                condenser.recondense_all(
                    [
                        (entry.condensed, codes)
                        for codes, entry in kept_entries
                        if entry.condensed is not None
                    ]
                )
            )
            for codes, entry in kept_entries:
                again = next(corrected) if entry.condensed is not None else None
                kept = entry.backend if self._given_instance else None
                updated = self._condensed_entry(
                    codes, self.theta, 0, False, condenser, kept, entry, again
                )
                condensed.append((codes, updated))
        if self._sparse_backend is not None:  # in place: after everything else that may raise
            recent = self._sparse_entries.items() or self._cache.items()
            vector_map = compiled.vector_map(recent[-1][0])
            q, l, u = vector_map.vectors(vector_map.products(self.theta))
            self._sparse_backend.update_matrix(compiled.A, q, l, u)
        self.compiled, self._condenser = compiled, condenser
        for codes, entry in condensed:
            self._cache.store(codes, replace(entry, key=self._next_key()))
        if self._background:  # the sparse stand-in serves them until condensed again
            # each schedule's entry of the old QP, if made: condensed again from its basis
            previous = {
                key: future.result()
                for key, future in self._pending.items()
                if future.done() and not future.cancelled() and future.exception() is None
            }
            for future in self._pending.values():
                future.cancel()
            kept_entries = self._cache.items()
            stale += [codes for codes, _ in kept_entries]
            previous |= {codes.tobytes(): entry for codes, entry in kept_entries}
            self._pending.clear()
            self._cache.clear()
            for codes in stale:
                self._condense_in_background(codes, previous.get(codes.tobytes()))
            if stale and self._sparse_backend is None:  # set up now, not in a control step
                self._sparse_entries.store(stale[-1], self._sparse_entry(stale[-1]))
        sparse_caches = [self._sparse_entries] + ([self._cache] if self.form == "sparse" else [])
        for cache in sparse_caches:
            for codes, _ in cache.items():
                cache.store(codes, self._sparse_plan(codes))

    def _next_key(self) -> int:
        """A new key for a schedule's vectors (:meth:`QPBackend.update_vectors`)."""
        self._keys += 1
        return self._keys

    # -- solving -----------------------------------------------------------------------

    def prepare(self, schedules: Sequence[Sequence[str] | Sequence[int] | IntArray]) -> None:
        """Do the one-time work for these schedules now instead of at their first solve.

        Sparse form: sets the backend up (once) and builds each schedule's vector
        map. Condensed form: condenses and sets up one backend per schedule (with
        the current parameter values), so that a real-time loop never pays for
        a first-seen schedule.
        """
        for schedule in schedules:
            self._scheduled(self.compiled.encode_schedule(schedule))

    def solve(
        self,
        schedule: Sequence[str] | Sequence[int] | str | IntArray | None = None,
        parameters: Mapping[str, ArrayLike] | None = None,
        warm_start: bool = True,
    ) -> MPCSolution:
        """Solve for the current parameters under a mode schedule.

        Parameters
        ----------
        schedule : sequence of mode names or indices, one per step, or one name
            ``None`` means the first declared mode at every step.
        parameters : mapping, optional
            Parameter values to set first (see :meth:`set`).
        warm_start : bool
            Start from the backend's previous solution or working set (its
            default). ``False`` starts from zero primal and dual values: a cold
            start for OSQP and DAQP (interior-point backends always start cold).

        Raises
        ------
        ParameterError
            When a parameter was never set or holds a non-finite value, or the
            products of the parameter maps are out of range.
        """
        start = time.perf_counter()
        if parameters:
            self.set(parameters)
        if self._unset:
            missing = [name for name in self.compiled.parameters if name in self._unset]
            raise ParameterError(f"parameters never set: {missing}")
        if (  # an encoded schedule already seen: its entry (only checked ones are stored)
            type(schedule) is np.ndarray
            and schedule.dtype is _INT64
            and schedule.shape == self._schedule_shape
            and (entry := self._cache.lookup(schedule)) is not None
        ):
            codes = schedule
        else:
            entry, codes = self._lookup(schedule)
        backend, plan = entry.backend, entry.plan
        if backend.verify_residuals:
            self._framed = entry.condensed
            backend.objective_frame = self._objective_frame
        if warm_start and plan.fused:
            raw = backend.solve_affine(
                plan.matrix, self.theta, plan.offset, plan.vectors, entry.key, plan.limit
            )
            if raw is None:
                plan.reject(self.theta)
        elif warm_start:
            raw = backend.solve_vectors(plan.evaluate(self.theta), entry.key)
        else:
            backend.update_vectors(plan.evaluate(self.theta), entry.key)
            raw = backend.solve(x0=np.zeros(backend.n), y0=np.zeros(backend.m))
        theta = self.theta.copy()
        condensed, expanded = entry.condensed, None
        if condensed is not None and condensed.check_rows.size and raw.x is not None:
            expanded = condensed.expand(raw.x, theta)
            if not condensed.satisfies_checked_rows(expanded, theta, CONDENSED_CHECK_TOL):
                raw, expanded = _checked_row_failure(raw, condensed, expanded, theta), None
        self.solves += 1
        return MPCSolution(
            raw,
            time.perf_counter() - start,
            codes,
            self.compiled,
            theta,
            condensed,
            expanded,
            entry.readouts,
        )

    def _objective_offset(self) -> float:
        """What the QP being solved leaves out of the reported objective, in its units.

        :attr:`MPCSolution.objective` is the backend's ``1/2 x'Px + q'x`` over
        the cost scaling plus the cost's parameter-only constant, and in the
        condensed form plus the cost at the particular solution ``x(w = 0)``
        of the schedule being solved.
        """
        compiled, condensed, unit = self.compiled, self._framed, self._objective_frame.unit
        if condensed is None:
            return unit * compiled.objective_constant(self.theta)
        origin = condensed.expand(np.zeros(condensed.n), self.theta)
        return unit * compiled.objective(compiled.unscale(origin), self.theta)

    def _lookup(
        self, schedule: Sequence[str] | Sequence[int] | str | IntArray | None
    ) -> tuple[_Scheduled, IntArray]:
        """The entry of ``schedule`` and its codes, checked (:meth:`solve` finds stored ones)."""
        codes = self.compiled.encode_schedule(schedule)
        if self._background:
            return self._without_waiting(codes), codes
        return self._scheduled(codes), codes

    @property
    def evictions(self) -> int:
        """How many schedules were evicted from the cache so far."""
        return self._cache.evictions

    @property
    def returns(self) -> int:
        """How many evicted schedules came back and were set up again."""
        return self._cache.returns

    def wait_for_schedules(self) -> None:
        """Block until every schedule condensing in the background is ready (``"background"``)."""
        for future in list(self._pending.values()):
            future.result()

    def _without_waiting(self, codes: IntArray) -> _Scheduled:
        """The condensed entry if ready, else the sparse form's while a worker condenses it."""
        entry = self._cache.lookup(codes)
        if entry is not None:
            return entry
        key = codes.tobytes()
        future = self._pending.get(key)
        if future is None:
            self._condense_in_background(codes)
        elif future.done():
            del self._pending[key]
            return self._store(codes, future.result())  # a failed setup raises here
        entry = self._sparse_entries.lookup(codes)
        if entry is None:
            entry = self._sparse_entries.store(codes.copy(), self._sparse_entry(codes))
        return entry

    def _condense_in_background(self, codes: IntArray, previous: _Scheduled | None = None) -> None:
        """Queue ``codes`` for the worker thread (condensed on the current parameter values).

        ``previous``: its entry before a predictor update (see :meth:`_condensed_entry`).
        """
        if self._worker is None:
            self._worker = ThreadPoolExecutor(1, thread_name_prefix="condense")
        condenser = self._checked_condenser()
        self._pending[codes.tobytes()] = self._worker.submit(
            self._condensed_entry,
            codes.copy(),
            self.theta.copy(),
            self._next_key(),
            False,
            condenser,
            None,
            previous,
        )

    def _scheduled(self, codes: IntArray) -> _Scheduled:
        """The entry of the encoded schedule ``codes``, made on first sight.

        A new entry's backend gets the schedule's first vectors through its
        checks: set up (the sparse form's first schedule, every condensed one)
        or a checked update (the sparse form's later schedules).
        """
        entry = self._cache.lookup(codes)
        if entry is not None:
            return entry
        if self.form == "sparse":
            entry = self._sparse_entry(codes)
        else:
            self._keys += 1
            entry = self._condensed_entry(codes, self.theta, self._keys, True)
        return self._store(codes, entry)

    def _sparse_entry(self, codes: IntArray) -> _Scheduled:
        """A sparse-form entry; the shared backend gets the first vectors through its checks."""
        vector_map = self.compiled.vector_map(codes)
        q, l, u = vector_map.vectors(vector_map.products(self.theta))
        if self._sparse_backend is None:
            if self.form == "sparse":
                self._sparse_backend = self._set_up(self.compiled.P, q, self.compiled.A, l, u)
            else:  # the background's stand-in: a backend of its own
                self._sparse_backend = make_backend(self._solver_name, **self._settings)
                self._sparse_backend.setup(self.compiled.P, q, self.compiled.A, l, u)
        else:
            self._sparse_backend.update(q, l, u)
        return self._sparse_plan(codes, vector_map)

    def _sparse_plan(self, codes: IntArray, vector_map: VectorMap | None = None) -> _Scheduled:
        """The sparse-form entry of ``codes`` on the shared backend as it is set up now."""
        backend = self._sparse_backend
        assert backend is not None
        vector_map = vector_map or self.compiled.vector_map(codes)
        return _Scheduled(
            StepPlan(vector_map, *backend.layout(), fuse=False), backend, None, self._next_key()
        )

    def _condensed_entry(
        self,
        codes: IntArray,
        theta: FloatArray,
        key: int,
        reuse: bool,
        condenser: Condenser | None = None,
        backend: QPBackend | None = None,
        previous: _Scheduled | None = None,
        recondensed: CondensedQP | None = None,
    ) -> _Scheduled:
        """Condense ``codes`` and set a backend up on its first vectors (those of ``theta``).

        ``reuse``: take the kept backend instance if there is one (not from a
        worker thread, which only makes new ones). ``condenser``: another
        QP's (default: this solver's). ``backend``: set this one up again.
        ``previous``: the schedule's entry before a predictor update (its
        condensation made again from its basis, :meth:`Condenser.recondense
        <hybrid_deepc.compile.condensed.Condenser.recondense>`, and a new
        backend set up like its backend, :meth:`QPBackend.setup_like
        <hybrid_deepc.backends.QPBackend.setup_like>`). ``recondensed``: that
        condensation, made already (:meth:`Condenser.recondense_all
        <hybrid_deepc.compile.condensed.Condenser.recondense_all>`).
        """
        condenser = condenser or self._checked_condenser()
        if recondensed is not None:
            condensed = recondensed
        elif previous is None or previous.condensed is None:
            condensed = condenser.condense(codes)
        else:
            condensed = condenser.recondense(previous.condensed, codes)
        vector_map = condensed.vector_map
        f, lo, hi = vector_map.vectors(vector_map.products(theta))
        # H = T' P T, symmetrised, of the compiled P checked once: convex
        if backend is not None:
            backend.setup(condensed.H, f, condensed.G, lo, hi, convex=True)
        elif previous is not None:
            backend = make_backend(self._solver_name, **self._settings)
            backend.setup_like(previous.backend, condensed.H, f, condensed.G, lo, hi)
        elif reuse:
            backend = self._set_up(condensed.H, f, condensed.G, lo, hi, convex=True)
        else:
            backend = make_backend(self._solver_name, **self._settings)
            backend.setup(condensed.H, f, condensed.G, lo, hi, convex=True)
        return _Scheduled(
            StepPlan(vector_map, *backend.layout(), fuse=True), backend, condensed, key
        )

    def _checked_condenser(self) -> Condenser:
        """The solver's condenser; made on first use, after checking the compiled ``P`` for all.

        Every condensed ``H = T' P T`` (symmetrised) of a symmetric positive
        semi-definite ``P`` is one too: its backend's setup skips that check.
        A predictor update changes ``A`` only, so the check holds for the
        condensers of updated QPs as well.

        Raises
        ------
        BackendError
            When the compiled ``P`` is not symmetric positive semi-definite.
        """
        if self._condenser is None:
            check_symmetric_convex(check_matrix("P", self.compiled.P, (None, None)))
            self._condenser = Condenser(self.compiled)
        return self._condenser

    def _store(self, codes: IntArray, entry: _Scheduled) -> _Scheduled:
        """Cache ``entry``, warning when evictions have turned a whole cache over."""
        returns = self._cache.returns
        self._cache.store(codes.copy(), entry)
        if self._cache.returns > returns and self._cache.returns % self._cache.capacity == 0:
            warnings.warn(
                f"MPCSolver: {self._cache.returns} schedules condensed and set up again after "
                f"their eviction from a cache of {self._cache.capacity} "
                f"(max_cached_schedules; {self._cache.evictions} evictions): the loop cycles "
                f"through more schedules than the cache holds; raise max_cached_schedules",
                CacheThrashWarning,
                stacklevel=4,
            )
        return entry
