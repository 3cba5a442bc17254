"""A drawn problem declared through hybrid_deepc's public API and solved there."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_deepc import MPCSolver
from hybrid_deepc.compile import CompiledQP
from hybrid_deepc.data import Trajectory
from hybrid_deepc.model import HybridMPC
from hybrid_deepc.predictors import DataTransitionMatrix
from tests.differential.spec import ProblemSpec


@dataclass
class Declared:
    """The declared problem, its fitted predictor (if any) and its parameter values."""

    mpc: HybridMPC
    predictor: DataTransitionMatrix | None
    values: dict[str, np.ndarray]


def fit_predictor(spec: ProblemSpec) -> DataTransitionMatrix | None:
    """The data block's predictor (raises the library's DataError on unfit data)."""
    block = spec.data_block
    if block is None:
        return None
    data = Trajectory(block.data.u, block.data.outputs())
    return DataTransitionMatrix.fit(
        data, block.t_ini, spec.horizon, lambda_g=block.lambda_g, lambda_y=block.lambda_y
    )


def declare(spec: ProblemSpec, predictor: DataTransitionMatrix | None) -> Declared:
    """The problem of ``spec`` written with :class:`HybridMPC` (see :mod:`.spec`)."""
    N, nx, nu = spec.horizon, spec.nx, spec.nu
    names = spec.mode_names
    mpc = HybridMPC(horizon=N, modes=names)
    x_box = spec.x_box or (None, None)
    u_box = spec.u_box or (None, None)
    x = mpc.state("x", dim=nx, lb=x_box[0], ub=x_box[1])
    u = mpc.input("u", dim=nu, lb=u_box[0], ub=u_box[1])
    y = mpc.auxiliary("y")
    x0 = mpc.parameter("x0", dim=nx)
    x_ref = mpc.parameter("x_ref", dim=nx, steps=N + 1)
    values: dict[str, np.ndarray] = {"x0": spec.x0, "x_ref": spec.x_ref}
    mpc.constrain(x[1:] == spec.A @ x[:-1] + spec.B @ u + spec.e[:, None] @ y, name="dynamics")
    mpc.constrain(x[:1] == x0, name="initial")
    w = None
    if spec.data_block is not None:
        w = mpc.auxiliary("w")
        inputs = [u[:, c] for c in spec.data_block.channels]
        if spec.data_block.state_input == "current":
            inputs.insert(0, x[:-1, 0])
        elif spec.data_block.state_input == "next":
            inputs.insert(0, x[1:, 0])
        mpc.data_dynamics("w", predictor, inputs=inputs, output=w)
        values["w.u_ini"] = spec.data_block.u_ini
        values["w.y_ini"] = spec.data_block.y_ini
    if any(mode.cap_channel is not None for mode in spec.modes):
        umax = mpc.parameter("umax", dim=nu)
        values["umax"] = spec.umax
    if any(mode.floor for mode in spec.modes):
        xmin = mpc.parameter("xmin")
        values["xmin"] = np.array([spec.xmin])
    for name, mode in zip(names, spec.modes, strict=True):
        if mode.coupling == "zero":
            mpc.constrain(y == 0, when=name, name=f"{name}.no_force")
        elif mode.coupling == "data":
            mpc.constrain(y == w, when=name, name=f"{name}.data_force")
        elif mode.coupling == "affine":
            mpc.constrain(y == mode.k[None, :] @ x[:-1] + mode.r, when=name, name=f"{name}.law")
        if mode.cap_channel is not None:
            c = mode.cap_channel
            mpc.constrain(u[:, c] <= umax[:, c], when=name, name=f"{name}.cap")
        if mode.floor:
            mpc.constrain(x[1:, 0] >= xmin, when=name, start=1, name=f"{name}.floor")
        if mode.mixed is not None:
            a, b, h = mode.mixed
            mpc.constrain(
                a[None, :] @ x[:-1] + b[None, :] @ u <= h, when=name, name=f"{name}.mixed"
            )
    mpc.minimize(x - x_ref, spec.q, name="tracking")
    mpc.minimize(u, spec.r, name="effort")
    mpc.minimize(y, spec.wy, name="force")
    if spec.deepc is not None:
        block = spec.deepc
        v = mpc.auxiliary("v", steps=block.steps)
        data = Trajectory(block.data.u, block.data.outputs())
        mpc.deepc(
            "dc",
            data,
            block.t_ini,
            inputs=u[: block.steps, 0],
            outputs=v,
            lambda_g=block.lambda_g,
            lambda_y=block.lambda_y,
        )
        mpc.minimize(v - block.v_ref, block.weight, name="deepc_output")
        values["dc.u_ini"] = block.u_ini
        values["dc.y_ini"] = block.y_ini
    return Declared(mpc, predictor, values)


@dataclass
class LibraryResult:
    """What one backend and form returned for one schedule."""

    status: str
    objective: float
    values: dict[str, np.ndarray] | None
    #: The solver's own verdict where the library turned it down (``info["reported"]``).
    reported: str | None = None


def solve_all(
    compiled: CompiledQP,
    values: dict[str, np.ndarray],
    backend: str,
    form: str,
    schedules: tuple[tuple[int, ...], ...],
    settings: dict,
) -> list[LibraryResult]:
    """Solve every schedule in turn on one :class:`MPCSolver` (schedule switches included)."""
    solver = MPCSolver(compiled, backend, form=form, **settings)
    solver.set(values)
    results = []
    for schedule in schedules:
        solution = solver.solve([compiled.modes[code] for code in schedule])
        values = solution.values() if solution.found else None
        results.append(
            LibraryResult(
                solution.status.value,
                float(solution.objective),
                {name: np.array(value) for name, value in values.items()} if values else None,
                solution.raw.info.get("reported"),
            )
        )
    return results
