"""Benchmark of the QP solver backends on a QP of the PogoX DAPC size.

``python -m solvers_bench.backends`` (or ``hybrid-deepc bench-backends``)
builds a sparse QP shaped like the DAPC of DESIGN.md (horizon 20, states
``z``, ``zdot``, thrust, contact force, the predictor's output and future
inputs: 142 variables, 202 rows, of which 122 equalities in use including a
dense 20x40 predictor block, 20 thrust boxes, and 60 mode-conditional rows
switched off; contact stiffness 200 N/m by default), then solves it 500 times
in sequence with slowly changing ``q`` (reference) and ``l``/``u`` (measured
state, predictor history). With the ``hopping`` schedule the contact
schedule (ground 12 steps, flight 28) shifts by one step per solve, so the
row-type pattern changes at nearly every step, cycling through 32 distinct
patterns; with ``fixed`` it stays put. Both run by default.

Per backend and schedule it reports the median and 95th percentile of the
wall time of ``update`` + ``solve`` and of the solver's own reported time,
the median of their difference (Python, copies and the solver's own update
work), the number of solver setups, failed solves, and the largest error of ``x``
(relative to the largest entry of the reference) and of the thrust (N)
against a tight-tolerance Clarabel solution of each step. Every backend runs with
its solver's default tolerances unless ``--settings`` says otherwise. Prints a
markdown table, saves JSON and a plot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from tqdm import tqdm

from hybrid_deepc.backends import make_backend
from solvers_bench.timing import TimingSummary, time_calls

HORIZON = 20
DT = 0.005  # s, 200 Hz
MASS = 1.0  # kg
GRAVITY = 9.81  # m/s^2
Z_NOMINAL = 0.45  # m, body height at touch-down
Z_REFERENCE = 0.4  # m, mean reference height (below Z_NOMINAL: the contact pushes up)
Q_Z, Q_ZDOT, R_THRUST = 5e6, 5e5, 5e1  # thesis weights
REGULARISATION = 1e-3  # on force and predictor variables
THRUST_MAX = 20.0  # N
GROUND_STEPS, FLIGHT_STEPS = 12, 28
DEFAULT_BACKENDS = ["osqp", "clarabel", "piqp", "daqp", "highs", "cvxpy", "cvxpy:OSQP"]


@dataclass(frozen=True)
class Layout:
    """Offsets of the variable blocks of the DAPC-like QP (each block has ``size`` entries)."""

    z: int = 0  # z_0 .. z_N (m)
    zdot: int = HORIZON + 1  # zdot_0 .. zdot_N (m/s)
    thrust: int = 2 * (HORIZON + 1)  # u_0 .. u_{N-1} (N)
    force: int = 2 * (HORIZON + 1) + HORIZON  # F_k acting on the body (N)
    predicted: int = 2 * (HORIZON + 1) + 2 * HORIZON  # predictor output F_g,k (N)
    z_ground: int = 2 * (HORIZON + 1) + 3 * HORIZON  # predictor input z_g,k (m)
    zdot_ground: int = 2 * (HORIZON + 1) + 4 * HORIZON  # predictor input zdot_g,k (m/s)
    n: int = 2 * (HORIZON + 1) + 5 * HORIZON


@dataclass
class DapcLikeQP:
    """Matrices and row groups of the benchmark QP; :meth:`vectors` gives one step's data."""

    P: sp.csc_matrix
    A: sp.csc_matrix
    G_ini: np.ndarray  # (HORIZON, 3 * 30): past z, zdot, F -> predicted force
    rows_flight: np.ndarray  # F = 0, z_g = 0, zdot_g = 0, per horizon step
    rows_ground: np.ndarray  # F = F_g, z_g = z - z_nominal, zdot_g = zdot
    rows_predictor: np.ndarray
    rows_thrust: np.ndarray

    def vectors(self, step: int, schedule: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``q``, ``l``, ``u`` at control step ``step`` (slow drift of reference and state)."""
        layout = Layout()
        t = step * DT
        times = t + DT * np.arange(HORIZON + 1)
        z_ref = Z_REFERENCE + 0.05 * np.sin(2.0 * times)
        zdot_ref = 0.1 * np.cos(2.0 * times)
        q = np.zeros(layout.n)
        q[layout.z + 1 : layout.zdot] = -Q_Z * z_ref[1:]
        q[layout.zdot + 1 : layout.thrust] = -Q_ZDOT * zdot_ref[1:]
        m = self.A.shape[0]
        l = np.full(m, -np.inf)
        u = np.full(m, np.inf)
        fixed = np.r_[0, 1, 2 + np.arange(2 * HORIZON)]  # initial state, dynamics
        rhs = np.zeros(fixed.size)
        rhs[0] = Z_REFERENCE + 0.04 * np.sin(2.0 * t)  # measured z (m)
        rhs[1] = 0.08 * np.cos(2.0 * t)  # measured zdot (m/s)
        rhs[2 + HORIZON :] = -DT * GRAVITY
        l[fixed] = u[fixed] = rhs
        history = np.sin(0.5 * t + np.arange(self.G_ini.shape[1]))
        l[self.rows_predictor] = u[self.rows_predictor] = self.G_ini @ history
        l[self.rows_thrust], u[self.rows_thrust] = 0.0, THRUST_MAX
        phase = (step if schedule == "hopping" else 0) + np.arange(HORIZON)
        ground = phase % (GROUND_STEPS + FLIGHT_STEPS) < GROUND_STEPS
        for mode_rows, active in ((self.rows_ground, ground), (self.rows_flight, ~ground)):
            on = mode_rows[:, active].ravel()
            l[on] = u[on] = 0.0
        z_ground_rows = self.rows_ground[1, ground]
        l[z_ground_rows] = u[z_ground_rows] = -Z_NOMINAL
        return q, l, u


def dapc_like_qp(seed: int = 0, stiffness: float = 200.0) -> DapcLikeQP:
    """The benchmark QP: dynamics, dense predictor block, mode-conditional rows, thrust box.

    Parameters
    ----------
    seed : int
        Seed of the predictor's dense perturbation and history gain.
    stiffness : float
        Contact stiffness (N/m) in the predictor's future block; damping is
        1/100 of it (N s/m). At 2000 N/m the QP is ill-conditioned enough that
        OSQP and HiGHS at default settings fail on a part of the steps.
    """
    rng = np.random.default_rng(seed)
    L, N = Layout(), HORIZON
    k = np.arange(N)
    weights = np.full(L.n, REGULARISATION)
    weights[L.z + 1 : L.zdot] = Q_Z
    weights[L.zdot + 1 : L.thrust] = Q_ZDOT
    weights[L.thrust : L.force] = R_THRUST
    P = sp.diags(weights, format="csc")
    rows: list[tuple[int, int, float]] = [(0, L.z, 1.0), (1, L.zdot, 1.0)]
    for step in k:  # z+ = z + dt zdot; zdot+ = zdot + dt (u + F) / m - dt g
        r = 2 + step
        rows += [(r, L.z + step + 1, 1.0), (r, L.z + step, -1.0), (r, L.zdot + step, -DT)]
        r = 2 + N + step
        rows += [(r, L.zdot + step + 1, 1.0), (r, L.zdot + step, -1.0)]
        rows += [(r, L.thrust + step, -DT / MASS), (r, L.force + step, -DT / MASS)]
    base = 2 + 2 * N
    damping = stiffness / 100.0
    G_future = np.hstack(
        [
            -stiffness * (np.eye(N) + 0.05 * rng.standard_normal((N, N))),
            -damping * (np.eye(N) + 0.05 * rng.standard_normal((N, N))),
        ]
    )
    for step in k:  # F_g - G_future [z_g; zdot_g] = G_ini w_ini
        rows.append((base + step, L.predicted + step, 1.0))
        rows += [(base + step, L.z_ground + j, -G_future[step, j]) for j in range(N)]
        rows += [(base + step, L.zdot_ground + j, -G_future[step, N + j]) for j in range(N)]
    rows_predictor = base + k
    base += N
    rows_flight = base + np.arange(3 * N).reshape(3, N)
    for step in k:
        rows.append((rows_flight[0, step], L.force + step, 1.0))
        rows.append((rows_flight[1, step], L.z_ground + step, 1.0))
        rows.append((rows_flight[2, step], L.zdot_ground + step, 1.0))
    base += 3 * N
    rows_ground = base + np.arange(3 * N).reshape(3, N)
    for step in k:
        rows += [(rows_ground[0, step], L.force + step, 1.0)]
        rows += [(rows_ground[0, step], L.predicted + step, -1.0)]
        rows += [(rows_ground[1, step], L.z_ground + step, 1.0)]
        rows += [(rows_ground[1, step], L.z + step, -1.0)]
        rows += [(rows_ground[2, step], L.zdot_ground + step, 1.0)]
        rows += [(rows_ground[2, step], L.zdot + step, -1.0)]
    base += 3 * N
    rows_thrust = base + k
    rows += [(base + step, L.thrust + step, 1.0) for step in k]
    r, c, v = (np.array(column) for column in zip(*rows, strict=True))
    A = sp.csc_matrix((v, (r.astype(int), c.astype(int))), shape=(base + N, L.n))
    G_ini = 0.1 * rng.standard_normal((N, 90))
    return DapcLikeQP(P, A, G_ini, rows_flight, rows_ground, rows_predictor, rows_thrust)


def run_backend(
    name: str,
    settings: dict[str, object],
    qp: DapcLikeQP,
    steps: list[tuple[np.ndarray, ...]],
    x_ref: np.ndarray,
) -> dict[str, object]:
    """Set up on the first step, then time ``update`` + ``solve`` over the others."""
    backend = make_backend(name, **settings)
    q, l, u = steps[0]
    start = time.perf_counter()
    backend.setup(qp.P, q, qp.A, l, u)
    backend.solve()
    setup_time = time.perf_counter() - start
    feed = iter(steps[1:])
    solutions = []

    def step() -> None:
        q, l, u = next(feed)
        backend.update(q, l, u)
        solutions.append(backend.solve())

    wall = time_calls(step, len(steps) - 1, warmup=0)
    solver = np.array([solution.solver_time for solution in solutions])
    found = [index for index, solution in enumerate(solutions) if solution.status.found]
    # Errors of the found solutions against the reference of the same step, NaN if none.
    error = np.full((1, Layout().n), np.nan)
    if found:
        error = np.abs(np.array([solutions[index].x for index in found]) - x_ref[1:][found])
    wall_summary, solver_summary = TimingSummary.of(wall), TimingSummary.of(solver)
    return {
        "backend": backend.name,
        "settings": settings,
        "setup_calls": backend.setup_calls,
        "first_setup_ms": setup_time * 1e3,
        "failures": len(solutions) - len(found),
        "wall_p50_ms": wall_summary.p50 * 1e3,
        "wall_p95_ms": wall_summary.p95 * 1e3,
        "solver_p50_ms": solver_summary.p50 * 1e3,
        "solver_p95_ms": solver_summary.p95 * 1e3,
        "overhead_p50_ms": float(np.median(wall - solver)) * 1e3,
        "max_rel_error_x": float(error.max() / np.abs(x_ref).max()),
        "max_thrust_error_N": float(error[:, Layout().thrust : Layout().force].max()),
    }


def benchmark(
    backends: Sequence[str],
    schedules: Sequence[str],
    n_steps: int,
    stiffness: float = 200.0,
    settings: dict[str, dict[str, object]] | None = None,
    seed: int = 0,
) -> list[dict[str, object]]:
    """Rows of results, one per (schedule, backend); ``settings`` maps names to solver settings."""
    settings = settings or {}
    qp = dapc_like_qp(seed, stiffness)
    results = []
    for schedule in schedules:
        steps = [qp.vectors(step, schedule) for step in range(n_steps + 1)]
        reference = make_backend("clarabel", tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10)
        q, l, u = steps[0]
        reference.setup(qp.P, q, qp.A, l, u)
        x_ref = []
        for q, l, u in steps:
            reference.update(q, l, u)
            x_ref.append(reference.solve().x)
        for name in tqdm(backends, desc=f"backends ({schedule} schedule)", unit="backend"):
            row = run_backend(name, settings.get(name, {}), qp, steps, np.array(x_ref))
            results.append({"schedule": schedule, **row})
    return results


def report(rows: list[dict[str, object]], n_steps: int, stiffness: float) -> str:
    """Markdown table of the results."""
    lines = [
        f"{n_steps} sequential solves, DAPC-size QP ({Layout().n} variables, "
        f"{dapc_like_qp().A.shape[0]} rows, contact stiffness {stiffness:g} N/m), "
        "default solver tolerances; times in ms",
        "",
        "| schedule | backend | settings | setups | failed | update+solve p50 | p95 "
        "| solver p50 | p95 | outside solver p50 | max rel. error x | max thrust error (N) |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        settings = ", ".join(f"{key}={value}" for key, value in row["settings"].items())
        lines.append(
            f"| {row['schedule']} | {row['backend']} | {settings or 'default'} "
            f"| {row['setup_calls']} | {row['failures']} "
            f"| {row['wall_p50_ms']:.3f} | {row['wall_p95_ms']:.3f} "
            f"| {row['solver_p50_ms']:.3f} | {row['solver_p95_ms']:.3f} "
            f"| {row['overhead_p50_ms']:.3f} | {row['max_rel_error_x']:.1e} "
            f"| {row['max_thrust_error_N']:.1e} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict[str, object]], path: Path) -> None:
    """Bars of the median update+solve time per backend (p95 as whiskers), one panel a schedule."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    schedules = list(dict.fromkeys(row["schedule"] for row in rows))
    figure, axes = plt.subplots(1, len(schedules), figsize=(6 * len(schedules), 4), squeeze=False)
    for axis, schedule in zip(axes[0], schedules, strict=True):
        subset = [row for row in rows if row["schedule"] == schedule]
        names = [str(row["backend"]) for row in subset]
        positions = np.arange(len(subset))
        for offset, key, label in ((-0.2, "wall", "update+solve"), (0.2, "solver", "solver")):
            p50 = np.array([row[f"{key}_p50_ms"] for row in subset])
            p95 = np.array([row[f"{key}_p95_ms"] for row in subset])
            axis.bar(positions + offset, p50, 0.4, label=f"{label} (median)")
            axis.errorbar(positions + offset, p50, yerr=[0 * p50, p95 - p50], fmt="none", c="k")
        axis.set_yscale("log")
        axis.set_xticks(positions, names, rotation=30, ha="right")
        axis.set_ylabel("time per step (ms), whisker: p95")
        axis.set_title(f"{schedule} schedule")
    figure.legend(*axes[0][0].get_legend_handles_labels(), loc="lower center", ncol=2)
    figure.tight_layout(rect=(0, 0.08, 1, 1))
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(args: argparse.Namespace) -> int:
    """Run the benchmark, print the table, save JSON and the plot."""
    rows = benchmark(
        args.backends, args.schedule, args.steps, args.stiffness, json.loads(args.settings)
    )
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(report(rows, args.steps, args.stiffness))
    plot(rows, out / "backends.png")
    (out / "backends.json").write_text(json.dumps(rows, indent=2))
    print(f"plot: {out / 'backends.png'}  json: {out / 'backends.json'}")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of the backend benchmark."""
    parser.add_argument("--backends", nargs="+", default=DEFAULT_BACKENDS, help="backend names")
    parser.add_argument(
        "--schedule", nargs="+", choices=["hopping", "fixed"], default=["fixed", "hopping"]
    )
    parser.add_argument("--steps", type=int, default=500, help="sequential solves timed")
    parser.add_argument(
        "--stiffness", type=float, default=200.0, help="contact stiffness of the predictor (N/m)"
    )
    parser.add_argument(
        "--settings",
        default="{}",
        help='solver settings per backend as JSON, e.g. \'{"osqp": {"eps_abs": 1e-5}}\'',
    )
    parser.add_argument("--out", default="runs/bench", help="output folder")
    parser.set_defaults(handler=run)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``bench-backends`` subcommand."""
    add_arguments(subparsers.add_parser("bench-backends", help="time the QP solver backends"))


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m solvers_bench.backends``."""
    parser = argparse.ArgumentParser(prog="python -m solvers_bench.backends", description=__doc__)
    add_arguments(parser)
    args = parser.parse_args(argv)
    return args.handler(args)


if __name__ == "__main__":
    sys.exit(main())
