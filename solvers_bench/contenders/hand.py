"""The anchors: what an expert writes by hand for the same QPs, without hybrid_deepc's solver layer.

They take only the compiled QP's matrices and layout
(:class:`~hybrid_deepc.compile.CompiledQP`: ``P``, ``A``, the affine maps of
``theta``, the conditional rows, the parameter and signal blocks, the
variables' scaling, which they fold into their read-outs) and call the
solver libraries directly; none of :mod:`hybrid_deepc.control`,
:mod:`hybrid_deepc.backends` or :mod:`hybrid_deepc.compile.condensed` is used.
They measure what the library's per-step path costs over a hand-written loop
(:func:`solvers_bench.runner.run_case` interleaves them with the hybrid_deepc
contenders and compares their answers).

* ``hand:daqp``: every schedule of the case condensed ahead (untimed, in
  :meth:`HandDaqp.prepare`, written here: the equalities eliminated through
  the non-input variables when that block is square and well conditioned,
  else through an orthonormal null-space basis), unit rows as DAQP's simple
  bounds (bounded variables first), one ``daqp.Model`` per schedule. Per
  step: the parameter vector written from the step's values, one numpy
  product for ``f``, the bounds and the read-out signal's offset,
  ``Model.update`` and ``Model.solve``, the read-out signal.
* ``hand:osqp``: the sparse QP in ``osqp.OSQP``, set up on the first step's
  vectors (as ``hd:osqp/sparse`` is, so that both run the same iterations).
  Per step: the parameter vector, ``q``, ``l``, ``u`` from the sparse maps,
  the schedule's switched-off rows set free, ``update(q=, l=, u=)``,
  ``solve()``, the read-out signal.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import daqp
import numpy as np
import osqp
import scipy.linalg
import scipy.sparse as sp

from hybrid_deepc.arrays import FloatArray, IntArray
from hybrid_deepc.compile.sparse import CompiledQP
from solvers_bench.runner import Case, Contender, Outcome, Step

#: Largest condition number of the input elimination's map for which the inputs are
#: kept as the condensed variables (the rule documented for hybrid_deepc's condensed form).
MAX_ELIMINATION_COND = 30.0


def _parameter_views(compiled: CompiledQP, theta: FloatArray) -> dict[str, FloatArray]:
    """Writable views of ``theta``, one per parameter, shaped like its values."""
    return {
        name: theta[block.indices].reshape(block.shape)
        for name, block in compiled.parameters.items()
    }


def _unit_scale(compiled: CompiledQP) -> FloatArray:
    """Each variable's factor to the signals' units (``x = D x_hat`` of a scaled QP; else ones)."""
    return np.ones(compiled.n) if compiled.scaling is None else compiled.scaling.variables


def _active_rows(compiled: CompiledQP, codes: IntArray) -> np.ndarray:
    """Which rows of ``A`` are switched on under the encoded schedule ``codes``."""
    active = np.ones(compiled.m, dtype=bool)
    allowed = compiled.conditional_allowed[
        np.arange(compiled.conditional_rows.size), codes[compiled.conditional_steps]
    ]
    active[compiled.conditional_rows[~allowed]] = False
    return active


@dataclass
class _Condensed:
    """One schedule's dense QP in DAQP's order and its maps (see :func:`_condense`)."""

    model: Any  # daqp.Model
    matrix: FloatArray  # [f; bupper; blower; readout offset] = matrix @ theta + offset
    offset: FloatArray
    vectors: FloatArray
    f: FloatArray
    upper: FloatArray
    lower: FloatArray
    readout_offset: FloatArray
    readout_map: FloatArray  # readout = readout_map @ x_daqp + readout_offset
    T: FloatArray  # x = T @ x_daqp + t0 + T_theta @ theta (in the signals' units)
    t0: FloatArray
    T_theta: FloatArray


def _condense(compiled: CompiledQP, codes: IntArray, readout: slice) -> _Condensed:
    """Eliminate the schedule's equalities and set a DAQP model up on the dense QP."""
    A = compiled.A.toarray()
    P = compiled.P.toarray()
    L_theta, U_theta = compiled.L_theta.toarray(), compiled.U_theta.toarray()
    active = _active_rows(compiled, codes)
    equal = np.flatnonzero(active & compiled.equality)
    bounded = np.isfinite(compiled.l0) | np.isfinite(compiled.u0)
    inequal = np.flatnonzero(active & ~compiled.equality & bounded)
    n = compiled.n
    E = A[equal]
    inputs = np.zeros(n, dtype=bool)
    for name, block in compiled.variables.items():
        inputs[block.indices] = compiled.variable_kinds[name] == "input"
    free, basic = np.flatnonzero(inputs), np.flatnonzero(~inputs)
    T = S = None
    if basic.size == equal.size and free.size:
        E_B = E[:, basic]
        if np.linalg.cond(E_B) < 1e10:
            T = np.zeros((n, free.size))
            T[free, np.arange(free.size)] = 1.0
            T[basic] = -np.linalg.solve(E_B, E[:, free])
            S = np.zeros((n, equal.size))
            S[basic] = np.linalg.inv(E_B)
            if np.linalg.cond(T) > MAX_ELIMINATION_COND:
                T = S = None
    if T is None or S is None:
        T, S = scipy.linalg.null_space(E), np.linalg.pinv(E)
    t0 = S @ compiled.l0[equal]
    T_theta = S @ L_theta[equal]
    H = T.T @ P @ T
    H = 0.5 * (H + H.T)
    f0 = T.T @ (P @ t0 + compiled.q0)
    F_theta = T.T @ (P @ T_theta + compiled.Q_theta.toarray())
    G = A[inequal] @ T
    shift0, shift_theta = A[inequal] @ t0, A[inequal] @ T_theta
    l0, u0 = compiled.l0[inequal], compiled.u0[inequal]
    lo0 = np.where(np.isfinite(l0), l0 - shift0, -np.inf)
    hi0 = np.where(np.isfinite(u0), u0 - shift0, np.inf)
    Lo = np.where(np.isfinite(l0)[:, None], L_theta[inequal] - shift_theta, 0.0)
    Hi = np.where(np.isfinite(u0)[:, None], U_theta[inequal] - shift_theta, 0.0)
    scale = np.abs(G).max(axis=1)
    if (scale <= 1e-12 * max(scale.max(initial=0.0), 1.0)).any():
        raise ValueError("hand:daqp: a bound row does not depend on the condensed variables")
    # unit rows are DAQP's simple bounds, on the first variables: bounded variables first
    k = T.shape[1]
    single = np.flatnonzero(np.count_nonzero(np.abs(G) > 0, axis=1) == 1)
    variable = np.argmax(np.abs(G[single]) > 0, axis=1)
    bounded_vars, first = np.unique(variable, return_index=True)
    bound_rows = single[first]
    general = np.setdiff1d(np.arange(G.shape[0]), bound_rows)
    perm = np.concatenate([bounded_vars, np.setdiff1d(np.arange(k), bounded_vars)])
    order = np.concatenate([bound_rows, general])
    coefficient = np.concatenate([G[bound_rows, bounded_vars], np.ones(general.size)])
    flip = coefficient < 0
    upper0 = np.where(flip, lo0[order], hi0[order]) / coefficient
    lower0 = np.where(flip, hi0[order], lo0[order]) / coefficient
    upper_map = np.where(flip[:, None], Lo[order], Hi[order]) / coefficient[:, None]
    lower_map = np.where(flip[:, None], Hi[order], Lo[order]) / coefficient[:, None]
    # x in the signals' units: D (T w + t0 + T_theta theta)
    D = _unit_scale(compiled)
    T, t0, T_theta = T * D[:, None], t0 * D, T_theta * D[:, None]
    matrix = np.vstack([F_theta[perm], upper_map, lower_map, T_theta[readout]])
    offset = np.concatenate([f0[perm], upper0, lower0, t0[readout]])
    rows = order.size
    model = daqp.Model()
    flag, _ = model.setup(
        np.ascontiguousarray(H[np.ix_(perm, perm)]),
        np.zeros(k),
        np.ascontiguousarray(G[general][:, perm]),
        np.full(rows, np.inf),
        np.full(rows, -np.inf),
        np.zeros(rows, dtype=np.intc),
    )
    if flag < 0:
        raise ValueError(f"hand:daqp: setup failed with exit flag {flag}")
    vectors = np.empty(matrix.shape[0])
    return _Condensed(
        model=model,
        matrix=np.ascontiguousarray(matrix),
        offset=offset,
        vectors=vectors,
        f=vectors[:k],
        upper=vectors[k : k + rows],
        lower=vectors[k + rows : k + 2 * rows],
        readout_offset=vectors[k + 2 * rows :],
        readout_map=np.ascontiguousarray(T[readout][:, perm]),
        T=T[:, perm],
        t0=t0,
        T_theta=T_theta,
    )


def _readout(compiled: CompiledQP, case: Case) -> slice:
    """The entries of ``x`` that the loop reads every step (all of ``x`` without a read-out)."""
    return compiled.variables[case.readout].indices if case.readout else slice(0, compiled.n)


class HandDaqp(Contender):
    """``hand:daqp``; see the module docstring."""

    name = "hand:daqp"
    family = "hand"
    anchors = "hd:daqp/condensed"

    def __init__(self) -> None:
        self.settings: dict[str, Any] = {}

    def prepare(self, case: Case) -> None:
        """Condense every schedule of the case and set its model up (untimed)."""
        compiled = case.compiled
        self.theta = np.zeros(compiled.n_theta)
        self.views = _parameter_views(compiled, self.theta)
        readout = _readout(compiled, case)
        self.schedules: dict[bytes, _Condensed] = {}
        for step in case.steps:
            key = step.codes.tobytes()
            if key not in self.schedules:
                self.schedules[key] = _condense(compiled, step.codes, readout)

    def step(self, step: Step) -> Outcome:
        """Parameters, one product, ``update``, ``solve``, the read-out signal."""
        for name, value in step.values.items():
            self.views[name][...] = value
        plan = self.schedules[step.codes.tobytes()]
        np.matmul(plan.matrix, self.theta, out=plan.vectors)
        plan.vectors += plan.offset
        plan.model.update(f=plan.f, bupper=plan.upper, blower=plan.lower)
        x, _, flag, info = plan.model.solve()
        readout = plan.readout_map @ x
        readout += plan.readout_offset
        payload = (plan, x, self.theta.copy(), readout)
        return Outcome(flag == 1, payload, info["solve_time"], info["iterations"])

    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """``x`` of the compiled QP from the condensed solution (untimed)."""
        if not outcome.solved:
            return None
        plan, w, theta, _ = outcome.payload
        return plan.T @ w + plan.t0 + plan.T_theta @ theta

    def readout(self, outcome: Outcome) -> FloatArray | None:
        """The read-out signal of the step (flat)."""
        return outcome.payload[3] if outcome.solved else None


class HandOsqp(Contender):
    """``hand:osqp``; see the module docstring.

    Parameters
    ----------
    settings : dict
        OSQP settings (those of ``hd:osqp/sparse``).
    """

    name = "hand:osqp"
    family = "hand"
    anchors = "hd:osqp/sparse"

    def __init__(self, settings: dict[str, Any]) -> None:
        self.settings = dict(settings)
        self.solver: osqp.OSQP | None = None

    def prepare(self, case: Case) -> None:
        """The maps and each schedule's switched-off rows; OSQP is set up on the first step."""
        compiled = self.compiled = case.compiled
        self.theta = np.zeros(compiled.n_theta)
        self.views = _parameter_views(compiled, self.theta)
        self.readout_rows = _readout(compiled, case)
        self.unit_scale = _unit_scale(compiled)
        self.readout_scale = self.unit_scale[self.readout_rows]
        self.off: dict[bytes, IntArray] = {}
        for step in case.steps:
            key = step.codes.tobytes()
            if key not in self.off:
                self.off[key] = np.flatnonzero(~_active_rows(compiled, step.codes))
        self.solver = None

    def _vectors(self, step: Step) -> tuple[FloatArray, FloatArray, FloatArray]:
        compiled = self.compiled
        for name, value in step.values.items():
            self.views[name][...] = value
        q = compiled.Q_theta @ self.theta
        q += compiled.q0
        l = compiled.L_theta @ self.theta
        l += compiled.l0
        u = compiled.U_theta @ self.theta
        u += compiled.u0
        off = self.off[step.codes.tobytes()]
        l[off] = -np.inf
        u[off] = np.inf
        return q, l, u

    def step(self, step: Step) -> Outcome:
        """Vectors, ``update`` (``setup`` on the first step), ``solve``, the read-out signal."""
        q, l, u = self._vectors(step)
        if self.solver is None:
            self.solver = osqp.OSQP()
            compiled = self.compiled
            P = sp.triu(compiled.P, format="csc")
            self.solver.setup(P, q, compiled.A, l, u, verbose=False, **self.settings)
        else:
            self.solver.update(q=q, l=l, u=u)
        result = self.solver.solve(raise_error=False)
        solved = result.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        readout = result.x[self.readout_rows] * self.readout_scale
        return Outcome(
            solved,
            (result.x, readout),
            result.info.solve_time + result.info.polish_time,
            result.info.iter,
        )

    def decision_vector(self, outcome: Outcome) -> FloatArray | None:
        """OSQP's ``x`` in the signals' units (untimed)."""
        return outcome.payload[0] * self.unit_scale if outcome.solved else None

    def readout(self, outcome: Outcome) -> FloatArray | None:
        """The read-out signal of the step (flat)."""
        return outcome.payload[1] if outcome.solved else None
