"""The PogoX MHE case: the generic moving horizon estimator on a PogoX-like linear model.

Model (``problems/pogox/mhe.py`` is not on main yet, so the generic
:class:`~hybrid_deepc.estimation.mhe.MovingHorizonEstimator` runs on this
linear model): state ``(z, zdot, F)`` with ``F`` the leg force as a random
walk, ``z+ = z + dt zdot``, ``zdot+ = zdot + dt (u + F) / m - dt g``; ``z`` and
``zdot`` measured (standard deviations 1 mm and 1 cm/s), thrust ``u`` known.
Process noise standard deviations: 1e-4 m, 1e-3 m/s, 2 N per step; the force
is bounded below by -5 N. Window of 20 measurements.

Sequence: the thrust and the true ``z``, ``zdot`` of the recorded DAPC
closed loop (:mod:`solvers_bench.cases.dapc`) with seeded measurement noise;
the estimator runs on PIQP with its solver wrapped to record every window QP
(the estimator keeps its :class:`~hybrid_deepc.control.MPCSolver` in
``_solver``). The case replays those QPs; the median of the whole
``update()`` (Kalman arrival cost included) on the recording backend is
reported as ``update_p50_us``.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import scipy.linalg

from hybrid_deepc.data import FloatArray
from hybrid_deepc.estimation.mhe import LinearModel, MovingHorizonEstimator
from problems.pogox.params import RobotParams, SimulationParams
from solvers_bench.cases.dapc import record
from solvers_bench.cases.lti import flat_parameters
from solvers_bench.cases.recording import RecordingSolver
from solvers_bench.modelling import Modeller, Writer
from solvers_bench.runner import Case

WINDOW = 20
MEASUREMENT_STD = np.array([1e-3, 1e-2])  # m, m/s
PROCESS_STD = np.array([1e-4, 1e-3, 2.0])  # m, m/s, N per step
FORCE_MIN = -5.0  # N
RECORDING_SOLVER = "piqp"


def pogox_model() -> LinearModel:
    """``(z, zdot, F)`` with the thrust as input (module docstring)."""
    robot, sim = RobotParams(), SimulationParams()
    dt, mass = sim.dt, robot.body_mass
    A = np.array([[1.0, dt, 0.0], [0.0, 1.0, dt / mass], [0.0, 0.0, 1.0]])
    B = np.array([[0.0], [dt / mass], [0.0]])
    H = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
    return LinearModel(A, B, H, np.array([0.0, -dt * sim.gravity, 0.0]))


def mhe_writer(model: LinearModel, P_inf: FloatArray, Q: FloatArray, R: FloatArray) -> Writer:
    """The window QP of :mod:`hybrid_deepc.estimation.mhe`, written step by step.

    In the estimator's variables: states scaled by ``sqrt(diag(P_inf))``, process
    noise whitened by the Cholesky factor of ``Q``, measurement residuals by the
    standard deviations of ``R`` (the same optimum and objective as the plain
    weighted least squares, better conditioned).
    """
    n, m, p, M = model.n, model.m, model.p, WINDOW
    scale = np.sqrt(np.diag(P_inf))
    S = np.diag(scale)
    arrival = scipy.linalg.cholesky(np.linalg.inv(P_inf))  # upper: ||arrival d||^2 = d' P^-1 d
    L_inv = scipy.linalg.solve_triangular(np.linalg.cholesky(Q), np.eye(n), lower=True)
    std = np.sqrt(np.diag(R))

    def write(modeller: Modeller) -> None:
        x = modeller.variable("x", M * n)  # scaled
        w = modeller.variable("w", (M - 1) * n)  # whitened
        v = modeller.variable("v", M * p)  # whitened
        u = modeller.parameter("u", (M - 1) * m)
        y = modeller.parameter("y", M * p)
        x_bar = modeller.parameter("x_bar", n)
        steps = M - 1
        next_state = np.kron(np.eye(steps), L_inv @ S)
        this_state = np.kron(np.eye(steps), L_inv @ model.A @ S)
        inputs = np.kron(np.eye(steps), L_inv @ model.B)
        modeller.equal(
            next_state @ x[n:]
            - this_state @ x[: steps * n]
            - inputs @ u
            - np.tile(L_inv @ model.d, steps)
            - w
        )
        whiten = np.kron(np.eye(M), np.diag(1.0 / std))
        modeller.equal(v - whiten @ y + (whiten @ np.kron(np.eye(M), model.H @ S)) @ x)
        forces = np.arange(2, M * n, n)
        modeller.box(x[forces], FORCE_MIN / scale[2], np.inf)
        modeller.squares(arrival @ (S @ x[:n] - x_bar), 1.0)
        modeller.squares(w, 1.0)
        modeller.squares(v, 1.0)

    return write


def mhe_case(contenders: list[str], cycles: int, out: Path, seed: int) -> Case:
    """The ``mhe`` case (see the module docstring)."""
    log = record(20, cycles, out).log
    rng = np.random.default_rng(seed)
    z = log["z"].astype(float) + MEASUREMENT_STD[0] * rng.standard_normal(log["z"].size)
    zdot = log["zdot"].astype(float) + MEASUREMENT_STD[1] * rng.standard_normal(z.size)
    thrust = log["thrust"].astype(float)
    model = pogox_model()
    Q, R = np.diag(PROCESS_STD**2), np.diag(MEASUREMENT_STD**2)
    lower = np.array([-np.inf, -np.inf, FORCE_MIN])
    estimator = MovingHorizonEstimator(
        model, WINDOW, Q, R, x0=[z[0], zdot[0], 0.0], lower=lower, solver=RECORDING_SOLVER
    )
    recorder = RecordingSolver(estimator._solver)
    estimator._solver = recorder
    updates = []
    for k in range(z.size):
        start = time.perf_counter()
        result = estimator.update(thrust[k - 1] if k else None, [z[k], zdot[k]])
        if result.source == "mhe":
            updates.append(time.perf_counter() - start)
    compiled = recorder.compiled
    return Case(
        name="mhe",
        description=(
            f"PogoX-like MHE (z, zdot, leg force), window {WINDOW}, on the recorded DAPC run: "
            f"{len(recorder.steps)} window QPs, sequential, warm-started"
        ),
        compiled=compiled,
        steps=recorder.steps,
        writer=mhe_writer(model, estimator.P_inf, Q, R),
        parameters=flat_parameters,
        contenders=contenders,
        extra={
            "variables": compiled.n,
            "rows": compiled.m,
            f"update_p50_us ({RECORDING_SOLVER})": round(float(np.median(updates)) * 1e6),
        },
    )
