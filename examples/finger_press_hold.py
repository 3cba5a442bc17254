"""A robot finger approaches, presses and holds a soft object: three modes, mode-conditional costs.

The fingertip (moving mass 0.05 kg, force input within +-5 N, SI units
throughout: m, m/s, N, s) starts 4 mm in front of a soft object. Its contact
force depends on the history of the indentation (a spring in parallel with a
relaxing Maxwell branch), so it is learnt from measured indentation/force
data by a data transition matrix. Each step of the horizon is in one of three
modes, each with its own constraints and costs:

* ``approach``: no contact (no force, in front of the surface); the cost
  tracks an approach speed;
* ``press``: in contact; the cost tracks a pressing force;
* ``hold``: in contact, the force kept inside a band (a hold band, hard
  constraint); the costs keep the finger still and, by a linear cost, the
  force as low inside the band as the stillness allows.

The force-tracking cost counts only while pressing, the stillness and the
linear force cost only while holding, the speed cost only while approaching
(``minimize(..., when=...)`` and ``minimize_linear(..., when=...)``). The
matrix entries span 1e-3 (indentation in m) to 1e3 (the object's stiffness,
N/m): a badly scaled QP. It is solved on every backend and form, which must
agree on the objective.

Run it with ``python examples/finger_press_hold.py``.
"""

from __future__ import annotations

import numpy as np

from hybrid_deepc import DataTransitionMatrix, HybridMPC, MPCSolver, Trajectory, hstack
from hybrid_deepc.compile import CompiledQP, compile_problem

DT = 0.01  # control period (s)
MASS = 0.05  # moving mass of the finger (kg)
U_MAX = 5.0  # actuator force limit (N)
T_INI, HORIZON = 6, 20
STIFFNESS = 300.0  # object's static stiffness (N/m)
BRANCH_STIFFNESS, BRANCH_DAMPING = 600.0, 30.0  # Maxwell branch (N/m, N s/m)
APPROACH_SPEED = 0.08  # (m/s)
PRESS_FORCE = 2.0  # (N)
HOLD_BAND = (1.8, 2.2)  # (N)
SCHEDULE = ["approach"] * 5 + ["press"] * 8 + ["hold"] * 7
#: Settings at which each backend certifies a point accurate well beyond 1e-6
#: relative in the objective (the defaults may be looser: see docs/backends.rst).
#: DAQP on the sparse form meets a singular Hessian (the force and indentation
#: carry no cost) and runs proximal-point iterations, stopped by ``eta_prox``:
#: at its default the point returned here fails the backend's residual check.
ACCURATE = {
    "osqp": {"eps_abs": 1e-9, "eps_rel": 1e-9, "polishing": True, "max_iter": 200_000},
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10},
    "piqp": {"eps_abs": 1e-10, "eps_rel": 1e-10},
    "daqp": {"eta_prox": 1e-12},
}


def object_forces(depth: np.ndarray, dt: float) -> np.ndarray:
    """Contact force (N) of the object for an indentation sequence ``depth`` (m), ``(T,)``.

    ``F = k0 d + f`` with ``f' = k1 d' - (k1 / c1) f``, integrated exactly over
    each sample at the backward-difference rate.
    """
    decay = np.exp(-dt * BRANCH_STIFFNESS / BRANCH_DAMPING)
    rate = np.diff(depth, prepend=0.0) / dt
    branch, forces = 0.0, np.empty(depth.size)
    for t in range(depth.size):
        branch = decay * branch + (1.0 - decay) * BRANCH_DAMPING * rate[t]
        forces[t] = STIFFNESS * depth[t] + branch
    return forces


def fit_object_model() -> DataTransitionMatrix:
    """Excite the object around 6 mm of indentation and fit its data transition matrix."""
    rng = np.random.default_rng(0)
    depth = 0.006 + 0.002 * rng.standard_normal(3000)  # (m), at 100 Hz
    data = Trajectory(depth, object_forces(depth, DT), dt=DT)
    model = DataTransitionMatrix.fit(data, T_INI, HORIZON, lambda_g=1e-6, lambda_y=1.0)
    test = 0.006 + 0.002 * rng.standard_normal(T_INI + HORIZON)
    force = object_forces(test, DT)
    predicted = model.predict(test[:T_INI], force[:T_INI], test[T_INI:])
    error = np.abs(predicted.ravel() - force[T_INI:]).max()
    print(f"object model: largest {HORIZON}-step prediction error {error:.2e} N")
    return model


def build_finger_mpc(model: DataTransitionMatrix) -> HybridMPC:
    """Finger dynamics, the three modes' constraints, the object's force, mode-conditional costs."""
    mpc = HybridMPC(horizon=HORIZON, modes=("approach", "press", "hold"), dt=DT)
    z, v = mpc.state("z"), mpc.state("v")  # fingertip past the object's surface (m), (m/s)
    u = mpc.input("u", lb=-U_MAX, ub=U_MAX)  # actuator force (N)
    F = mpc.auxiliary("F")  # force of the object on the finger (N)
    d, F_object = mpc.auxiliary("d"), mpc.auxiliary("F_object")  # indentation (m), its force
    x0 = mpc.parameter("x0", dim=2)

    mpc.constrain(hstack([z[:1], v[:1]]) == x0)
    mpc.constrain(z[1:] == z[:-1] + DT * v[1:])
    mpc.constrain(v[1:] == v[:-1] + DT * (u - F) / MASS)
    mpc.constrain(F == 0, when="approach")
    mpc.constrain(d == 0, when="approach")
    mpc.constrain(z[:-1] <= 0, when="approach")
    contact = ("press", "hold")
    mpc.constrain(d == z[:-1], when=contact)
    mpc.constrain(d >= 0, when=contact)
    mpc.constrain(F == F_object, when=contact)
    mpc.constrain(F >= HOLD_BAND[0], when="hold", name="band_low")
    mpc.constrain(F <= HOLD_BAND[1], when="hold", name="band_high")
    mpc.data_dynamics("object", model, inputs=[d], output=F_object)

    mpc.minimize(v[1:] - APPROACH_SPEED, 10.0, when="approach", start=1, name="speed")
    mpc.minimize(F - PRESS_FORCE, 1.0, when="press", name="press_force")
    mpc.minimize(v[1:], 10.0, when="hold", start=1, name="stillness")
    mpc.minimize_linear(F, 0.1, when="hold", name="gentle_hold")
    mpc.minimize(u, 1e-3, name="effort")
    return mpc


def compare_backends(compiled: CompiledQP) -> list[float]:
    """Solve one step under the three-mode schedule on every backend and form."""
    values = {
        "x0": [-0.004, 0.0],
        "object.u_ini": np.zeros((T_INI, 1)),
        "object.y_ini": np.zeros((T_INI, 1)),
    }
    objectives = []
    for name in ("osqp", "clarabel", "piqp", "daqp"):
        for form in ("sparse", "condensed"):
            solver = MPCSolver(compiled, name, form=form, **ACCURATE[name])
            solution = solver.solve(schedule=SCHEDULE, parameters=values)
            objective = f"{solution.objective:.10f}" if solution.found else "-"
            print(
                f"{name:>9} {form:<10} {solution.status!s:<16} objective {objective} "
                f"({solution.iterations} iterations)"
            )
            if solution.found:
                objectives.append(solution.objective)
                F = solution["F"][:, 0]
    hold = [step for step, mode in enumerate(SCHEDULE) if mode == "hold"]
    low, high = HOLD_BAND
    print(f"hold force {F[hold].min():.4f} .. {F[hold].max():.4f} N (band {low} .. {high} N)")
    return objectives


if __name__ == "__main__":
    compiled = compile_problem(build_finger_mpc(fit_object_model()))
    print(f"QP: {compiled.n} variables, {compiled.m} rows")
    objectives = compare_backends(compiled)
    spread = (max(objectives) - min(objectives)) / abs(min(objectives))
    print(f"{len(objectives)} of 8 solved, largest relative difference {spread:.1e}")
