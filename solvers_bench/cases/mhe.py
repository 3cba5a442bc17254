"""The PogoX MHE case: the window QP of :mod:`problems.pogox.estimation.mhe`'s estimator.

Sequence: one run of the estimation check (:func:`problems.pogox.checks.estimate.run_estimation`:
PD-driven hops on the mattress with the realistic sensors of
:data:`~problems.pogox.estimation.model.SENSOR_NOISE`, lost readings included), replayed
through a :class:`~problems.pogox.estimation.mhe.PogoXEstimator` whose window solver
records every QP it is asked (:class:`~solvers_bench.cases.recording.RecordingSolver`
wrapping the generic estimator's solver). The window's mode schedule
changes with the data: the contact-switch channel exists in flight only, and
lost or impact-rejected readings switch their channel off.

The usual way (:func:`mhe_writer`) writes the same window QP variable by
variable from the estimator's model, covariances and bounds: the states'
deviations from the nominal trajectory (a parameter) scaled by
``sqrt(diag(Pinf))``, process noise whitened by the Cholesky factor of ``Q``,
each measurement residual whitened by its standard deviation and gated by a
0/1 parameter that says whether that channel was measured at that row (the
whitened data enter through variables equal to them, which keeps the gated
rows free of parameters, as CVXPY's DPP rules need).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import scipy.linalg

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.estimation.mhe import MovingHorizonEstimator
from problems.pogox.checks.estimate import EstimationConfig, replay, run_estimation
from problems.pogox.estimation.mhe import PogoXEstimator
from problems.pogox.robot.terrains import MattressTerrain
from solvers_bench.cases.recording import RecordingSolver, warmup_length
from solvers_bench.modelling import Modeller, Writer
from solvers_bench.runner import Case, Step

RECORDING_SOLVER = "piqp"


def mhe_writer(estimator: MovingHorizonEstimator) -> Writer:
    """The window QP of :mod:`hybrid_deepc.estimation.mhe`, written step by step.

    Parameters
    ----------
    estimator : MovingHorizonEstimator
        Its model, window, ``Q``, ``R``, ``P_inf`` and state bounds define the QP.
    """
    model, M = estimator.model, estimator.window
    n, p = model.n, model.p
    scale = np.sqrt(np.diag(estimator.P_inf))
    S = np.diag(scale)
    arrival = scipy.linalg.cholesky(np.linalg.inv(estimator.P_inf))  # ||arrival d||^2 = d'P^-1 d
    L_inv = scipy.linalg.solve_triangular(np.linalg.cholesky(estimator.Q), np.eye(n), lower=True)
    std = np.sqrt(np.diag(estimator.R))
    lower, upper = np.tile(estimator.lower, M), np.tile(estimator.upper, M)
    bounded = np.flatnonzero(np.isfinite(lower) | np.isfinite(upper))

    def write(modeller: Modeller) -> None:
        x = modeller.variable("x", M * n)  # scaled deviation from the nominal trajectory
        w = modeller.variable("w", (M - 1) * n)  # whitened
        v = modeller.variable("v", M * p)  # whitened
        y = modeller.parameter("y", M * p)
        x_nom = modeller.parameter("x_nom", M * n)
        measured = modeller.parameter("measured", M * p)
        steps = M - 1
        modeller.equal(
            np.kron(np.eye(steps), L_inv @ S) @ x[n:]
            - np.kron(np.eye(steps), L_inv @ model.A @ S) @ x[: steps * n]
            - w
        )
        whiten = np.kron(np.eye(M), np.diag(1.0 / std))
        H = np.kron(np.eye(M), model.H)
        # the whitened innovations as variables, so that the gated rows hold no parameter (DPP)
        data = modeller.variable("data", M * p)
        modeller.equal(data - whiten @ y + (whiten @ H) @ x_nom)
        residual = v - data + (whiten @ H @ np.kron(np.eye(M), S)) @ x
        modeller.equal(modeller.gate(measured, residual))
        if bounded.size:
            states = np.kron(np.eye(M), S) @ x + x_nom
            modeller.box(states[bounded], lower[bounded], upper[bounded])
        modeller.squares(arrival @ (S @ x[:n]), 1.0)
        modeller.squares(w, 1.0)
        modeller.squares(v, 1.0)

    return write


def mhe_parameters(estimator: MovingHorizonEstimator) -> Callable[[Step], dict[str, FloatArray]]:
    """The writer's parameters of a recorded step: the window's values and measured flags.

    Parameters
    ----------
    estimator : MovingHorizonEstimator
        Whose window QP was recorded (its ``mode_channels`` decode the schedule).
    """
    flags = estimator.mode_channels.astype(float)

    def parameters(step: Step) -> dict[str, FloatArray]:
        values = {name: value.ravel() for name, value in step.values.items()}
        return values | {"measured": flags[step.codes].ravel()}

    return parameters


def mhe_case(contenders: list[str], cycles: int, heights: tuple[float, float], seed: int) -> Case:
    """The ``mhe`` case: ``cycles`` PD hops to apex levels in ``heights`` (m); module docstring."""
    config = EstimationConfig(cycles=cycles, heights=heights, seed=seed)
    recorded = run_estimation(MattressTerrain(), config, progress=False)
    estimator = PogoXEstimator(solver=RECORDING_SOLVER, solver_wrapper=RecordingSolver.wrap)
    window, recorder = estimator.window, RecordingSolver.of(estimator.solver)
    seconds = replay(estimator, recorded.thrusts, recorded.measurements)
    compiled = recorder.compiled
    steps = recorder.steps
    return Case(
        name="mhe",
        description=(
            f"PogoX MHE (z, momentum, accelerometer bias, leg force; window {window.window}) "
            f"on {cycles} PD hops with realistic sensors: {len(steps)} window QPs, sequential, "
            f"warm-started, {len({step.codes.tobytes() for step in steps})} distinct schedules"
        ),
        compiled=compiled,
        steps=steps,
        writer=mhe_writer(window),
        parameters=mhe_parameters(window),
        contenders=contenders,
        warmup=warmup_length(steps),
        readout="x",
        extra={
            "variables": compiled.n,
            "rows": compiled.m,
            f"update_p50_us ({RECORDING_SOLVER})": round(
                float(np.median(seconds[estimator.history().source == "mhe"])) * 1e6
            ),
        },
    )
