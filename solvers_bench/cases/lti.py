"""LTI cases on the four-tank benchmark: classic DeePC, and the data-length scaling.

System: the linearised four-tank process of Berberich, Köhler, Müller and
Allgöwer, "Data-Driven Model Predictive Control With Stability and Robustness
Guarantees", IEEE TAC 66(4), 2021, Section V (after Raff et al., 2006): four
states, two inputs, the two lower tank levels measured, sampled at 1 s. As
there: 400 data samples (150 with ``--quick``) of inputs uniform in [-1, 1], output noise uniform in
[-0.002, 0.002], history ``t_ini = n = 4``, horizon 30, weights
``Q = 3 I`` (outputs), ``R = 1e-4 I`` (inputs, around the steady-state input of
the set point), set point ``y_s = (0.65, 0.77)``, DeePC regularisation
``lambda_g = 0.1 * 0.002`` and ``lambda_y = 1000 / 0.002``. Ours: inputs
bounded to [-2, 2], and the set point changes every 50 steps (through four
points) so that the recorded sequence keeps moving.

Cases:

* ``deepc``: classic DeePC (``g`` as decision variable, one entry per Hankel
  column; :meth:`hybrid_deepc.model.HybridMPC.deepc`) against the same problem
  in CVXPY and CasADi (Hankel matrices built here with numpy);
* ``data-<T>``: the data transition matrix fitted on ``T`` samples
  (:meth:`~hybrid_deepc.predictors.DataTransitionMatrix.fit`, timed) inside
  the same tracking MPC; the per-step time should not depend on ``T``
  (``G`` has the same shape whatever the data length).

The sequences are closed loops of the MPC on the simulated system (recorded
with DAQP in the condensed form: one mode, so one condensation, and the same
closed loop as PIQP's to about 1e-5 in five times less time).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.compile import compile_problem
from hybrid_deepc.compile.sparse import CompiledQP
from hybrid_deepc.control import MPCSolver
from hybrid_deepc.data import Trajectory
from hybrid_deepc.model import HybridMPC, Signal
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.lti.system import DiscreteLTI
from solvers_bench.cases.recording import RecordingSolver
from solvers_bench.modelling import Modeller, Writer
from solvers_bench.runner import Case, Step

FOUR_TANK = DiscreteLTI(
    A=np.array(
        [
            [0.921, 0.0, 0.041, 0.0],
            [0.0, 0.918, 0.0, 0.033],
            [0.0, 0.0, 0.924, 0.0],
            [0.0, 0.0, 0.0, 0.937],
        ]
    ),
    B=np.array([[0.017, 0.001], [0.001, 0.023], [0.0, 0.061], [0.072, 0.0]]),
    C=np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]]),
    D=np.zeros((2, 2)),
    dt=1.0,
)
T_INI, HORIZON = 4, 30
Q_OUTPUT, R_INPUT = 3.0, 1e-4
NOISE = 0.002
LAMBDA_G, LAMBDA_Y = 0.1 * NOISE, 1000.0 / NOISE
U_BOUND = 2.0
SET_POINTS = np.array([[0.65, 0.77], [0.3, 0.5], [0.8, 0.4], [0.5, 0.9]])
SET_POINT_STEPS = 50
DTM_LAMBDA_G, DTM_LAMBDA_Y = 1.0, 1e4
RECORDING_SOLVER = "daqp"


def experiment(samples: int, seed: int) -> Trajectory:
    """Open-loop data: inputs uniform in [-1, 1], outputs with uniform noise."""
    rng = np.random.default_rng(seed)
    u = rng.uniform(-1.0, 1.0, (samples, 2))
    y = FOUR_TANK.simulate(u, np.zeros(4)) + rng.uniform(-NOISE, NOISE, (samples, 2))
    return Trajectory(u, y, dt=FOUR_TANK.dt)


def steady_input(y_ref: FloatArray) -> FloatArray:
    """The input that holds the outputs at ``y_ref`` (square DC gain)."""
    gain = FOUR_TANK.C @ np.linalg.solve(np.eye(4) - FOUR_TANK.A, FOUR_TANK.B)
    return np.asarray(np.linalg.solve(gain, y_ref), dtype=np.float64)


def tracking_mpc(ground: Callable[[HybridMPC, Signal, Signal], None]) -> HybridMPC:
    """The tracking MPC with the data-driven dynamics declared by ``ground``."""
    mpc = HybridMPC(horizon=HORIZON)
    u = mpc.input("u", dim=2, lb=-U_BOUND, ub=U_BOUND)
    y = mpc.auxiliary("y", dim=2)
    y_ref = mpc.parameter("y_ref", dim=2, steps=HORIZON)
    u_ref = mpc.parameter("u_ref", dim=2, steps=HORIZON)
    ground(mpc, u, y)
    mpc.minimize(y - y_ref, Q_OUTPUT, name="tracking")
    mpc.minimize(u - u_ref, R_INPUT, name="effort")
    return mpc


def record_loop(compiled: CompiledQP, history: str, steps: int, seed: int) -> list[Step]:
    """A closed loop of the compiled MPC on the four-tank system, every solve recorded."""
    rng = np.random.default_rng(seed + 1)
    recorder = RecordingSolver(MPCSolver(compiled, RECORDING_SOLVER))
    x = np.zeros(4)
    u_past, y_past = np.zeros((T_INI, 2)), np.zeros((T_INI, 2))
    for k in range(steps):
        y_ref = SET_POINTS[(k // SET_POINT_STEPS) % len(SET_POINTS)]
        recorder.set(
            {
                f"{history}.u_ini": u_past,
                f"{history}.y_ini": y_past,
                "y_ref": np.tile(y_ref, (HORIZON, 1)),
                "u_ref": np.tile(steady_input(y_ref), (HORIZON, 1)),
            }
        )
        solution = recorder.solve()
        u = solution["u"][0] if solution.found else np.zeros(2)
        y = FOUR_TANK.C @ x + rng.uniform(-NOISE, NOISE, 2)
        x = FOUR_TANK.A @ x + FOUR_TANK.B @ u
        u_past = np.vstack([u_past[1:], u])
        y_past = np.vstack([y_past[1:], y])
    return recorder.steps


def _costs(m: Modeller, u: object, y: object) -> None:
    y_ref, u_ref = m.parameter("y_ref", 2 * HORIZON), m.parameter("u_ref", 2 * HORIZON)
    m.box(u, -U_BOUND, U_BOUND)
    m.squares(y - y_ref, Q_OUTPUT)
    m.squares(u - u_ref, R_INPUT)


def deepc_writer(data: Trajectory) -> Writer:
    """Classic DeePC written with numpy Hankel matrices (time-major columns)."""
    depth = T_INI + HORIZON
    windows = np.lib.stride_tricks.sliding_window_view
    hu = windows(data.u, depth, axis=0).transpose(0, 2, 1).reshape(-1, 2 * depth).T
    hy = windows(data.y, depth, axis=0).transpose(0, 2, 1).reshape(-1, 2 * depth).T
    split = 2 * T_INI

    def write(m: Modeller) -> None:
        g = m.variable("deepc.g", hu.shape[1])
        sigma = m.variable("deepc.sigma", split)
        u, y = m.variable("u", 2 * HORIZON), m.variable("y", 2 * HORIZON)
        u_ini, y_ini = m.parameter("deepc.u_ini", split), m.parameter("deepc.y_ini", split)
        m.equal(hu[:split] @ g - u_ini)
        m.equal(hy[:split] @ g - sigma - y_ini)
        m.equal(hu[split:] @ g - u)
        m.equal(hy[split:] @ g - y)
        _costs(m, u, y)
        m.squares(g, LAMBDA_G)
        m.squares(sigma, LAMBDA_Y)

    return write


def dtm_writer(predictor: DataTransitionMatrix) -> Writer:
    """The tracking MPC with ``y = G_future u + G_ini [u_ini; y_ini]``."""

    def write(m: Modeller) -> None:
        u, y = m.variable("u", 2 * HORIZON), m.variable("y", 2 * HORIZON)
        u_ini, y_ini = m.parameter("plant.u_ini", 2 * T_INI), m.parameter("plant.y_ini", 2 * T_INI)
        G_u, G_y = np.split(predictor.G_ini, 2, axis=1)
        m.equal(y - predictor.G_future @ u - G_u @ u_ini - G_y @ y_ini)
        _costs(m, u, y)

    return write


def flat_parameters(step: Step) -> dict[str, FloatArray]:
    """Every parameter flattened time-major (the writers' layout)."""
    return {name: value.ravel() for name, value in step.values.items()}


def deepc_case(contenders: list[str], samples: int, steps: int, seed: int) -> Case:
    """The ``deepc`` case on ``samples`` data samples (see the module docstring)."""
    data = experiment(samples, seed)

    def ground(mpc: HybridMPC, u: Signal, y: Signal) -> None:
        mpc.deepc("deepc", data, T_INI, u, y, lambda_g=LAMBDA_G, lambda_y=LAMBDA_Y)

    compiled = compile_problem(tracking_mpc(ground))
    sequence = record_loop(compiled, "deepc", steps, seed)
    return Case(
        name="deepc",
        description=(
            f"classic DeePC (g as decision variable, {compiled.variables['deepc.g'].shape[1]} "
            f"Hankel columns) on the four-tank system, horizon {HORIZON}, t_ini {T_INI}: "
            f"{len(sequence)} closed-loop steps, sequential, warm-started"
        ),
        compiled=compiled,
        steps=sequence,
        writer=deepc_writer(data),
        parameters=flat_parameters,
        contenders=contenders,
        extra={"variables": compiled.n, "rows": compiled.m},
    )


def data_case(samples: int, contenders: list[str], steps: int, seed: int) -> Case:
    """The ``data-<samples>`` case: fit time and per-step time of the DTM tracking MPC."""
    data = experiment(samples, seed)
    fits = []
    for _ in range(3):
        start = time.perf_counter()
        predictor = DataTransitionMatrix.fit(
            data, T_INI, HORIZON, lambda_g=DTM_LAMBDA_G, lambda_y=DTM_LAMBDA_Y
        )
        fits.append(time.perf_counter() - start)

    def ground(mpc: HybridMPC, u: Signal, y: Signal) -> None:
        mpc.data_dynamics("plant", predictor, inputs=u, output=y)

    compiled = compile_problem(tracking_mpc(ground))
    sequence = record_loop(compiled, "plant", steps, seed)
    return Case(
        name=f"data-{samples}",
        description=(
            f"four-tank tracking MPC with the data transition matrix fitted on {samples} "
            f"samples, horizon {HORIZON}: {len(sequence)} closed-loop steps"
        ),
        compiled=compiled,
        steps=sequence,
        writer=dtm_writer(predictor),
        parameters=flat_parameters,
        contenders=contenders,
        group="data",
        scale=float(samples),
        extra={"fit_s": float(np.median(fits)), "method": predictor.method},
    )
