"""Framework overhead: per-step time of a compiled hybrid MPC against the solver's own time.

``python -m solvers_bench.framework`` builds the compliant-landing MPC at the
PogoX DAPC size (horizon 20, t_ini 30, signals z, v, u, F, d, Fs), replays a
sequence of parameter updates and mode schedules covering the four contact
sequence types (air, air to contact, contact, contact to air), and reports per
backend the median and p95 of the step time (``set`` of the parameters +
``solve``: vectors, backend update and solve, unpacking) next to the solver's own reported
time, with their ratio. Results are printed as a markdown table and saved as
JSON and a PNG plot.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from hybrid_deepc.control import MPCSolver
from problems.compliant.landing import build_landing_mpc

HORIZON, T_INI = 20, 30
CYCLE, CONTACT_START, CONTACT_END = 60, 20, 45


def schedule_at(step: int) -> list[str]:
    """Modes of a periodic hop seen by the window starting at ``step``."""
    phases = (step + np.arange(HORIZON)) % CYCLE
    return ["contact" if CONTACT_START <= k < CONTACT_END else "air" for k in phases]


def parameter_sequence(steps: int, seed: int) -> list[dict[str, np.ndarray]]:
    """Smoothly varying parameters: state, reference and the surface history windows."""
    rng = np.random.default_rng(seed)
    t = np.arange(steps)
    height = 0.05 * np.cos(2 * np.pi * t / CYCLE)
    velocity = np.gradient(height, 0.01)
    return [
        {
            "x0": [height[k], velocity[k]],
            "z_ref": np.full(HORIZON + 1, 0.02 * np.sin(k / 40.0)),
            "surface.u_ini": 1e-3 * rng.standard_normal((T_INI, 1)),
            "surface.y_ini": rng.standard_normal((T_INI, 1)),
        }
        for k in range(steps)
    ]


def run_backend(name: str, steps: int, warmup: int, seed: int) -> dict[str, float]:
    """Replay the sequence on one backend; times in microseconds."""
    compiled = build_landing_mpc(HORIZON, T_INI).compile()
    solver = MPCSolver(compiled, name)
    totals, solver_times, solved = [], [], 0
    sequence = parameter_sequence(steps + warmup, seed)
    schedules = [compiled.encode_schedule(schedule_at(k)) for k in range(len(sequence))]
    for k, values in enumerate(sequence):
        start = time.perf_counter()
        solver.set(values)
        solution = solver.solve(schedule=schedules[k])
        step = time.perf_counter() - start
        if k >= warmup:
            totals.append(step)
            solver_times.append(solution.solver_time)
            solved += solution.found
    total, own = np.array(totals) * 1e6, np.array(solver_times) * 1e6
    return {
        "backend": name,
        "form": solver.form,
        "steps": steps,
        "step_p50_us": float(np.median(total)),
        "step_p95_us": float(np.percentile(total, 95)),
        "solver_p50_us": float(np.nanmedian(own)),
        "solver_p95_us": float(np.nanpercentile(own, 95)),
        "overhead_ratio_p50": float(np.median(total) / np.nanmedian(own)),
        "success_rate": solved / steps,
        "setups": solver.setup_calls,
    }


def report(rows: list[dict[str, float]]) -> str:
    """Markdown table of the rows."""
    lines = [
        "| backend | form | step p50 (us) | step p95 (us) | solver p50 (us) | solver p95 (us) "
        "| step / solver (p50) | success | setups |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['backend']} | {row['form']} | {row['step_p50_us']:.0f} "
            f"| {row['step_p95_us']:.0f} | {row['solver_p50_us']:.0f} | {row['solver_p95_us']:.0f} "
            f"| {row['overhead_ratio_p50']:.2f} | {row['success_rate']:.3f} | {row['setups']} |"
        )
    return "\n".join(lines)


def plot(rows: list[dict[str, float]], path: Path) -> None:
    """Bar chart of step and solver medians per backend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [row["backend"] for row in rows]
    x = np.arange(len(rows))
    figure, axis = plt.subplots(figsize=(7, 4))
    axis.bar(x - 0.2, [row["step_p50_us"] for row in rows], 0.4, label="step (framework + solver)")
    axis.bar(x + 0.2, [row["solver_p50_us"] for row in rows], 0.4, label="solver's own time")
    axis.set_xticks(x, names)
    axis.set_yscale("log")
    axis.set_ylabel("median per step (us)")
    axis.set_title(f"Hybrid MPC, horizon {HORIZON}, t_ini {T_INI}")
    axis.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(args: argparse.Namespace) -> int:
    """Benchmark every requested backend, print, save JSON and PNG."""
    rows = [
        run_backend(name, args.steps, args.warmup, args.seed)
        for name in tqdm(args.backends, desc="framework benchmark", unit="backend")
    ]
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(report(rows))
    plot(rows, out / "framework_overhead.png")
    (out / "framework.json").write_text(json.dumps(rows, indent=2))
    print(f"plot: {out / 'framework_overhead.png'}  json: {out / 'framework.json'}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m solvers_bench.framework``."""
    parser = argparse.ArgumentParser(prog="python -m solvers_bench.framework", description=__doc__)
    parser.add_argument(
        "--backends", nargs="+", default=["osqp", "piqp", "clarabel", "daqp"], help="backends"
    )
    parser.add_argument("--steps", type=int, default=500, help="timed steps per backend")
    parser.add_argument("--warmup", type=int, default=30, help="untimed steps first")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/bench", help="output folder")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
