"""A cart presses against a soft foam pad with a target force: a hybrid data-driven MPC.

The cart (mass 0.5 kg, force input within +-10 N) starts 5 cm in front of a
foam pad and must press it with 3 N. The pad's force depends on the history of
its indentation (two relaxing branches), so it is learnt from measured
indentation/force data by a data transition matrix. The MPC has two modes,
``free`` and ``contact``, and the mode schedule of every step is chosen by
solving each candidate contact time and keeping the cheapest: the QP's
sparsity does not depend on the schedule, so each candidate only updates
vectors.

Run it with ``python examples/soft_wall_press.py``; the documentation's
tutorial explains it step by step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_deepc import (
    DataTransitionMatrix,
    HybridMPC,
    MPCSolution,
    MPCSolver,
    Trajectory,
    hstack,
    persistency_of_excitation,
)
from hybrid_deepc.compile import CompiledQP, compile_problem

DT = 0.01  # control period (s)
MASS = 0.5  # cart mass (kg)
FORCE_TARGET = 3.0  # pressing force (N)
SPEED_LIMIT = 0.15  # approach speed limit (m/s): the pad's viscous branches make impacts hard


@dataclass(frozen=True)
class FoamPad:
    """A foam pad: a spring in parallel with two Maxwell branches.

    ``F = k0 d + f1 + f2`` with ``f_i' = k_i d' - (k_i / c_i) f_i`` for the
    indentation ``d >= 0`` (cm). Stiffnesses in N/cm, dampings in N s/cm.
    """

    k0: float = 3.0
    k: tuple[float, float] = (8.0, 4.0)
    c: tuple[float, float] = (0.2, 1.0)

    def step(
        self, branches: np.ndarray, depth: float, rate: float, dt: float
    ) -> tuple[np.ndarray, float]:
        """Advance the branch forces ``(2,)`` (N) by ``dt`` (s) at a held rate (cm/s).

        Returns the new branch forces and the pad force (N) at ``depth`` (cm);
        each branch is integrated exactly.
        """
        decay = np.exp(-dt * np.divide(self.k, self.c))
        branches = decay * branches + (1.0 - decay) * np.multiply(self.c, rate)
        return branches, self.k0 * depth + float(branches.sum())

    def forces(self, depth: np.ndarray, dt: float) -> np.ndarray:
        """Pad force (N) for an indentation sequence ``depth`` (cm) sampled at ``dt``, ``(T,)``.

        The rate over each sample is the backward difference of ``depth``.
        """
        rate = np.diff(depth, prepend=0.0) / dt
        branches, out = np.zeros(2), np.empty(depth.size)
        for t in range(depth.size):
            branches, out[t] = self.step(branches, depth[t], rate[t], dt)
        return out


def fit_pad_model(pad: FoamPad, t_ini: int, horizon: int) -> DataTransitionMatrix:
    """Excite the pad with random indentations and fit its data transition matrix."""
    rng = np.random.default_rng(0)
    depth = 1.0 + 0.4 * rng.standard_normal(4000)  # around 1 cm, measured at 100 Hz
    data = Trajectory(depth, pad.forces(depth, DT), dt=DT)
    report = persistency_of_excitation(data.u, t_ini + horizon)
    print(f"excitation rank {report.rank} of {report.required} needed")
    model = DataTransitionMatrix.fit(data, t_ini, horizon, lambda_g=1e-3, lambda_y=1.0)
    # check it on data it has not seen: one horizon ahead from a measured history
    test = 1.0 + 0.4 * rng.standard_normal(t_ini + horizon)
    force = pad.forces(test, DT)
    predicted = model.predict(test[:t_ini], force[:t_ini], test[t_ini:])
    error = np.abs(predicted.ravel() - force[t_ini:]).max()
    print(f"pad model: largest {horizon}-step prediction error {error:.2e} N")
    return model


def build_press_mpc(pad_model: DataTransitionMatrix) -> HybridMPC:
    """The MPC: cart dynamics, contact modes, the pad's data-driven force, costs."""
    N = pad_model.horizon
    mpc = HybridMPC(horizon=N, modes=("free", "contact"), dt=DT)
    p, v = mpc.state("p"), mpc.state("v")  # position past the pad's surface (cm), velocity (m/s)
    u = mpc.input("u", lb=-10.0, ub=10.0)  # pushing force (N)
    F = mpc.auxiliary("F")  # force of the pad on the cart (N)
    d, F_pad = mpc.auxiliary("d"), mpc.auxiliary("F_pad")  # indentation, pad force
    x0, F_ref = mpc.parameter("x0", dim=2), mpc.parameter("F_ref")

    mpc.constrain(hstack([p[:1], v[:1]]) == x0)
    mpc.constrain(p[1:] == p[:-1] + 100 * DT * v[1:])  # 100 cm per m
    mpc.constrain(v[1:] == v[:-1] + DT * (u - F) / MASS)
    mpc.constrain(v[1:] <= SPEED_LIMIT)  # not v[0]: the measured velocity may exceed it
    # free: no force, in front of the pad; contact: the pad pushes back
    mpc.constrain(F == 0, when="free")
    mpc.constrain(d == 0, when="free")
    mpc.constrain(p[:-1] <= 0, when="free")
    mpc.constrain(d == p[:-1], when="contact")
    mpc.constrain(d >= 0, when="contact")
    mpc.constrain(F == F_pad, when="contact")
    mpc.data_dynamics("pad", pad_model, inputs=[d], output=F_pad)

    mpc.minimize(F - F_ref, 10.0)  # press with the target force, as early as possible
    mpc.minimize(v, 1.0)
    mpc.minimize(u, 1e-3)
    return mpc


def best_schedule(solver: MPCSolver, horizon: int, in_contact: bool) -> MPCSolution | None:
    """The cheapest solution over the candidate contact times (None if none solved).

    In contact, the only candidate is contact at every step; in front of the
    pad, free for the first ``s`` steps and in contact from step ``s`` on,
    for every ``s = 1 .. horizon`` (``horizon``: no contact at all).
    """
    best = None
    for s in [0] if in_contact else range(1, horizon + 1):
        solution = solver.solve(schedule=["free"] * s + ["contact"] * (horizon - s))
        if solution.found and (best is None or solution.objective < best.objective):
            best = solution
    return best


def simulate(solver: MPCSolver, pad: FoamPad, t_ini: int, horizon: int, seconds: float) -> dict:
    """Closed loop on the true cart and pad, integrated at a tenth of the control period.

    Returns the time of first contact (s), the force over the last half
    second (mean and largest deviation from the target, N) and the largest
    force (N).
    """
    substeps = 10
    h = DT / substeps
    p, v, u, force = -2.0, 0.0, 0.0, 0.0  # cm, m/s, N, N
    branches, depth = np.zeros(2), 0.0
    measured_d, measured_F = [0.0] * t_ini, [0.0] * t_ini  # at the control period
    forces, contact_time = [], None
    for step in range(int(seconds / DT)):
        solver.set(
            {
                "x0": [p, v],
                "F_ref": [FORCE_TARGET],
                "pad.u_ini": np.reshape(measured_d[-t_ini:], (t_ini, 1)),
                "pad.y_ini": np.reshape(measured_F[-t_ini:], (t_ini, 1)),
            }
        )
        solution = best_schedule(solver, horizon, in_contact=p > 0)
        if solution is not None:  # otherwise keep the previous force
            u = float(solution["u"][0, 0])
        for _ in range(substeps):
            rate, depth = (max(p, 0.0) - depth) / h, max(p, 0.0)
            branches, pad_force = pad.step(branches, depth, rate, h)
            force = max(pad_force, 0.0) if p > 0 else 0.0  # the pad pushes, never pulls
            v += h * (u - force) / MASS
            p += h * 100 * v
        measured_d.append(max(p, 0.0))
        measured_F.append(force)
        forces.append(force)
        if contact_time is None and p > 0:
            contact_time = (step + 1) * DT
    tail = np.asarray(forces[-int(0.5 / DT) :])
    return {
        "contact_time_s": contact_time,
        "force_mean_n": float(tail.mean()),
        "force_deviation_n": float(np.abs(tail - FORCE_TARGET).max()),
        "force_max_n": float(np.max(forces)),
    }


def compare_backends(compiled: CompiledQP, t_ini: int, schedule: list[str]) -> None:
    """Solve the first step under one schedule on several backends and forms."""
    values = {
        "x0": [-2.0, 0.0],
        "F_ref": [FORCE_TARGET],
        "pad.u_ini": np.zeros((t_ini, 1)),
        "pad.y_ini": np.zeros((t_ini, 1)),
    }
    for name, form in [
        ("daqp", "condensed"),
        ("osqp", "condensed"),
        ("osqp", "sparse"),
        ("clarabel", "sparse"),
        ("piqp", "sparse"),
    ]:
        solver = MPCSolver(compiled, name, form=form)
        solution = solver.solve(schedule=schedule, parameters=values)
        objective = f"{solution.objective:.6f}" if solution.found else "-"
        print(
            f"{name:>9} {form:<10} {solution.status!s:<16} objective {objective:>12}  "
            f"{solution.iterations:>5} iterations"
        )


def main() -> dict:
    t_ini, horizon = 10, 20
    pad = FoamPad()
    pad_model = fit_pad_model(pad, t_ini, horizon)
    compiled = compile_problem(build_press_mpc(pad_model))
    print(f"QP: {compiled.n} variables, {compiled.m} rows, {compiled.n_theta} parameters")
    compare_backends(compiled, t_ini, ["free"] * 14 + ["contact"] * (horizon - 14))
    solver = MPCSolver(compiled, "daqp")  # dense active set on the condensed QP
    result = simulate(solver, pad, t_ini, horizon, seconds=1.0)
    print(
        f"contact after {result['contact_time_s']:.2f} s; last 0.5 s: force "
        f"{result['force_mean_n']:.3f} N (target {FORCE_TARGET} N, largest deviation "
        f"{result['force_deviation_n']:.3f} N); peak {result['force_max_n']:.2f} N"
    )
    return result


if __name__ == "__main__":
    main()
