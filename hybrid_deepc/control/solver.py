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

The per-step path: :meth:`MPCSolver.set` checks the values it writes into the
parameter vector (shape, finiteness); :meth:`MPCSolver.solve` looks the
schedule up (an encoded ``int64`` schedule already seen skips its checks) and
takes its :class:`~hybrid_deepc.compile.sparse.VectorMap`: one product gives
every vector, checked finite (which also catches non-finite values written
through a :meth:`~MPCSolver.parameter_view`; ``l <= u`` holds by
construction), then the backend's update without its own checks (the first
vectors of every schedule go through them, at setup or in a checked update),
the solve, and in the condensed form one product back to ``x``.
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Literal

import numpy as np
import scipy.sparse as sp
from numpy.typing import ArrayLike

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.backends import BackendError, QPBackend, QPSolution, SolveStatus, make_backend
from hybrid_deepc.backends.cache import PatternCache
from hybrid_deepc.compile.condensed import CondensedQP, condense
from hybrid_deepc.compile.sparse import CompiledQP, ParameterError, VectorMap

Form = Literal["auto", "sparse", "condensed"]

#: Tolerance (relative to the bound scale) for the post-solve checks of the
#: eliminated equalities and fixed rows in the condensed form.
CONDENSED_CHECK_TOL = 1e-6


@dataclass(frozen=True)
class _Scheduled:
    """What the solves under one schedule need: its vector map, backend and condensation."""

    vector_map: VectorMap
    backend: QPBackend
    condensed: CondensedQP | None


@dataclass
class MPCSolution:
    """Result of :meth:`MPCSolver.solve`.

    Attributes
    ----------
    status : SolveStatus
    x : numpy.ndarray or None
        Full decision vector in the signals' units (unscaled,
        :meth:`CompiledQP.unscale <hybrid_deepc.compile.CompiledQP.unscale>`);
        ``None`` unless ``found``.
    iterations : int
    solver_time : float
        Solver's own reported time (s).
    total_time : float
        Wall time of the whole solve call (s): parameter update, vectors,
        backend update and solve, unpacking.
    schedule : numpy.ndarray of int
        The encoded mode schedule.
    raw : QPSolution
        The backend's result, on the QP it was given (scaled, and condensed in
        the condensed form).
    call_time : float
        Wall time (s) inside the solver library's calls of this solve's backend
        update and solve
        (:attr:`QPSolution.call_time <hybrid_deepc.backends.QPSolution>`).
    """

    status: SolveStatus
    x: FloatArray | None
    iterations: int
    solver_time: float
    total_time: float
    schedule: IntArray
    raw: QPSolution
    _compiled: CompiledQP = field(repr=False)
    _theta: FloatArray = field(repr=False)
    call_time: float = float("nan")
    form: Literal["sparse", "condensed"] = "sparse"

    @cached_property
    def duals(self) -> FloatArray | None:
        """Multipliers of the compiled QP's rows, shape ``(m,)``, in the signals' units.

        OSQP's sign convention (``P x + q + A' y = 0``, positive at an active
        upper bound) for the unscaled QP. Sparse form only: ``None`` in the
        condensed form (its backend's multipliers, in ``raw.y``, are those of
        the condensed rows), when not found, or when the backend reports none.
        """
        if self.x is None or self.form != "sparse" or self.raw.y is None:
            return None
        return self._compiled.unscale_duals(self.raw.y)

    @cached_property
    def objective(self) -> float:
        """Full cost including the parameter-only constant (NaN if not found).

        Computed on first access, outside the timed solve.
        """
        if self.x is None:
            return float("nan")
        return self._compiled.objective(self.x, self._theta)

    @property
    def found(self) -> bool:
        """True when the QP was solved."""
        return self.status.found and self.x is not None

    def __getitem__(self, name: str) -> FloatArray:
        """Values of signal ``name``, shape ``(steps, dim)``."""
        if self.x is None:
            raise KeyError(f"no values: the solve ended with status '{self.status}'")
        block = self._compiled.variables.get(name)
        if block is None:
            raise KeyError(f"unknown signal '{name}'; signals: {sorted(self._compiled.variables)}")
        return self.x[block.indices].reshape(block.shape)

    def values(self) -> dict[str, FloatArray]:
        """All signals by name, each ``(steps, dim)``."""
        if self.x is None:
            return {}
        return self._compiled.unpack(self.x)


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
        their condensation and backend).
    **settings
        Passed to the backend (solver settings, names as the solver spells them).
    """

    def __init__(
        self,
        compiled: CompiledQP,
        solver: str | QPBackend = "osqp",
        form: Form = "auto",
        max_cached_schedules: int = 128,
        **settings: Any,
    ) -> None:
        if form not in ("auto", "sparse", "condensed"):
            raise BackendError(f"form must be 'auto', 'sparse' or 'condensed', got {form!r}")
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
        self._schedule_shape = (compiled.horizon,)
        self.theta = np.zeros(compiled.n_theta)
        self._unset = set(compiled.parameters)
        self.solves = 0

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
    ) -> QPBackend:
        """A new backend set up with this problem; on failure the backend is kept for the next."""
        backend = self._new_backend()
        try:
            backend.setup(P, q, A, l, u)
        except BaseException:
            if self._prototype is None:
                self._prototype = backend
            raise
        return backend

    # -- parameters --------------------------------------------------------------------

    def set(self, values: Mapping[str, ArrayLike] | None = None, **kwargs: ArrayLike) -> None:
        """Set parameter values by name (``solver.set(z0=..., ref=...)`` or a mapping).

        Raises
        ------
        ParameterError
            On an unknown name, a wrong shape or NaN/inf; then no value of the
            call is stored (the solver is as it was).
        """
        items = (dict(values or {}) | kwargs) if kwargs else (values or {})
        self.compiled.pack_parameters(items, self.theta)
        if self._unset:
            self._unset.difference_update(items)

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
        block = self.compiled.parameters.get(name)
        if block is None:
            raise ParameterError(
                f"unknown parameter '{name}'; parameters: {sorted(self.compiled.parameters)}"
            )
        self._unset.discard(name)
        return self.theta[block.indices].reshape(block.shape)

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
        entry, codes = self._lookup(schedule)
        vector_map, backend = entry.vector_map, entry.backend
        products = vector_map.products(self.theta)
        backend.update(*vector_map.vectors(products), validate=False)
        if warm_start:
            raw = backend.solve()
        else:
            raw = backend.solve(x0=np.zeros(backend.n), y0=np.zeros(backend.m))
        x = raw.x if raw.status.found else None
        if x is not None and entry.condensed is not None:
            x = entry.condensed.expand_from(x, products)
            if not entry.condensed.satisfies_checked_rows(x, self.theta, CONDENSED_CHECK_TOL):
                call_time = raw.call_time
                raw = QPSolution.failed(
                    SolveStatus.PRIMAL_INFEASIBLE,
                    raw.iterations,
                    raw.solver_time,
                    reason="a row the condensed QP cannot enforce is violated",
                )
                raw.call_time, x = call_time, None
        if x is not None:
            x = self.compiled.unscale(x)
        self.solves += 1
        return MPCSolution(
            status=raw.status,
            x=x,
            iterations=raw.iterations,
            solver_time=raw.solver_time,
            call_time=raw.call_time,
            total_time=time.perf_counter() - start,
            schedule=codes,
            raw=raw,
            _compiled=self.compiled,
            _theta=self.theta.copy(),
            form=self.form,
        )

    def _lookup(
        self, schedule: Sequence[str] | Sequence[int] | str | IntArray | None
    ) -> tuple[_Scheduled, IntArray]:
        """The entry of ``schedule`` and its codes; a stored encoded schedule skips its checks."""
        if (
            isinstance(schedule, np.ndarray)
            and schedule.dtype == np.int64
            and schedule.shape == self._schedule_shape
        ):
            entry = self._cache.lookup(schedule)  # only checked schedules are stored
            if entry is not None:
                return entry, schedule
        codes = self.compiled.encode_schedule(schedule)
        return self._scheduled(codes), codes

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
            vector_map = self.compiled.vector_map(codes)
            q, l, u = vector_map.vectors(vector_map.products(self.theta))
            if self._sparse_backend is None:
                self._sparse_backend = self._set_up(self.compiled.P, q, self.compiled.A, l, u)
            else:
                self._sparse_backend.update(q, l, u)
            entry = _Scheduled(vector_map, self._sparse_backend, None)
        else:
            condensed = condense(self.compiled, codes)
            f, lo, hi = condensed.vectors(self.theta)
            backend = self._set_up(condensed.H, f, condensed.G, lo, hi)
            entry = _Scheduled(condensed.vector_map, backend, condensed)
        return self._cache.store(codes.copy(), entry)
