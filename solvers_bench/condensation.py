"""Benchmark of the condensed form's one-time work: condensing and preparing new schedules.

``python -m solvers_bench.condensation`` builds a 200-variable, three-mode
problem (a mass above a compliant surface, the README's example with a third
contact mode: air, contact, slip, horizon 33) and times

* :meth:`Condenser.condense <hybrid_deepc.compile.condensed.Condenser.condense>`
  of each of its first ``--schedules`` schedules (air, then contact, then slip,
  every split), and
* :meth:`MPCSolver.prepare <hybrid_deepc.control.MPCSolver.prepare>` of all of
  them with DAQP (condensation and solver setup),

and, with ``--dapc``, the condensation of every schedule of a recorded PogoX
DAPC loop (one hop, as the ``dapc`` benchmark case records it). BLAS runs on
one thread (the matrices are small; extra threads only contend on a shared
machine). The goals: at most 10 ms per condensation, ``prepare`` of 100
schedules under 1 s.
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from hybrid_deepc import DataTransitionMatrix, HybridMPC, MPCSolver, hstack
from hybrid_deepc.compile import CompiledQP, compile_problem
from hybrid_deepc.compile.condensed import Condenser
from hybrid_deepc.threads import single_blas_thread
from problems.compliant.surface import StandardLinearSolid

MODES = ("air", "contact", "slip")


def three_mode_problem(horizon: int = 33, t_ini: int = 10) -> CompiledQP:
    """The compliant-surface MPC with a third mode; ``6 horizon + 2`` variables."""
    dt, mass = 0.01, 2.0
    data = StandardLinearSolid().excitation_data(3000, dt)
    surface = DataTransitionMatrix.fit(data, t_ini, horizon, lambda_g=1e-3, lambda_y=1.0)
    mpc = HybridMPC(horizon=horizon, modes=MODES, dt=dt)
    z, v = mpc.state("z"), mpc.state("v")
    u = mpc.input("u", lb=0.0, ub=40.0)
    F, d, Fs = mpc.auxiliary("F"), mpc.auxiliary("d"), mpc.auxiliary("Fs")
    x0, z_ref = mpc.parameter("x0", dim=2), mpc.parameter("z_ref", steps=horizon + 1)
    mpc.constrain(hstack([z[:1], v[:1]]) == x0)
    mpc.constrain(z[1:] == z[:-1] + dt * v[:-1])
    mpc.constrain(v[1:] == v[:-1] + dt * ((u + F) / mass - 9.81))
    mpc.constrain(F == 0, when="air")
    mpc.constrain(d == 0, when="air")
    mpc.constrain(F == Fs, when="contact")
    mpc.constrain(d == -z[:-1], when="contact")
    mpc.constrain(F == 0.5 * Fs, when="slip")
    mpc.constrain(d == -z[:-1] - 0.01, when="slip")
    mpc.data_dynamics("surface", surface, inputs=[d], output=Fs)
    mpc.minimize(z - z_ref, 1e4)
    mpc.minimize(u, 1e-2)
    return compile_problem(mpc)


def schedules(horizon: int, count: int) -> list[list[str]]:
    """The first ``count`` schedules air^a contact^c slip^rest over every split."""
    found = []
    for air, contact in itertools.product(range(horizon + 1), repeat=2):
        if air + contact <= horizon:
            found.append(
                ["air"] * air + ["contact"] * contact + ["slip"] * (horizon - air - contact)
            )
    return found[:count]


def _summary(seconds: Sequence[float]) -> str:
    ms = np.asarray(seconds) * 1e3
    return f"p50 {np.median(ms):.1f} ms, max {ms.max():.1f} ms over {ms.size}"


def run(args: argparse.Namespace) -> int:
    """Time the condensations and the preparation; print the results."""
    with single_blas_thread():
        compiled = three_mode_problem(args.horizon)
        picked = schedules(args.horizon, args.schedules)
        codes = [compiled.encode_schedule(schedule) for schedule in picked]
        condenser = Condenser(compiled)
        seconds = []
        for code in codes:
            start = time.perf_counter()
            condenser.condense(code)
            seconds.append(time.perf_counter() - start)
        print(
            f"three-mode problem: {compiled.n} variables, {compiled.m} rows; "
            f"condense: {_summary(seconds)}"
        )
        solver = MPCSolver(compiled, "daqp", max_cached_schedules=max(128, len(picked)))
        solver.set(x0=[0.05, -0.8], z_ref=np.full(args.horizon + 1, -0.01))
        solver.set({"surface.u_ini": np.zeros((10, 1)), "surface.y_ini": np.zeros((10, 1))})
        start = time.perf_counter()
        solver.prepare(picked)
        print(f"prepare({len(picked)} schedules), DAQP: {time.perf_counter() - start:.3f} s")
        if args.dapc:
            from solvers_bench.cases.dapc import record

            recording = record(20, 1, Path(args.out))
            unique = {step.codes.tobytes(): step.codes for step in recording.steps}
            condenser = Condenser(recording.compiled)
            seconds = []
            for code in unique.values():
                start = time.perf_counter()
                condenser.condense(code)
                seconds.append(time.perf_counter() - start)
            print(f"PogoX DAPC: {recording.compiled.n} variables; condense: {_summary(seconds)}")
    print(f"load average {', '.join(f'{value:.1f}' for value in os.getloadavg())}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``python -m solvers_bench.condensation``."""
    parser = argparse.ArgumentParser(
        prog="python -m solvers_bench.condensation", description=__doc__
    )
    parser.add_argument("--horizon", type=int, default=33, help="horizon (6 N + 2 variables)")
    parser.add_argument("--schedules", type=int, default=100, help="schedules to condense")
    parser.add_argument("--dapc", action="store_true", help="also the recorded DAPC schedules")
    parser.add_argument("--out", default="runs/bench", help="folder of the DAPC recording log")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
