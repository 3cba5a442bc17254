"""A mass lands on a visco-elastic surface whose contact force is predicted from data."""

import numpy as np

from hybrid_deepc import DataTransitionMatrix, HybridMPC, MPCSolver, hstack
from hybrid_deepc.compile import compile_problem
from problems.compliant.surface import StandardLinearSolid


def build_landing_mpc(
    N: int = 25, t_ini: int = 10, dt: float = 0.01, mass: float = 2.0
) -> HybridMPC:
    """The compliant-landing MPC: a mass on a data-driven soft surface, ``N`` steps of ``dt`` (s).

    The surface (a standard linear solid, depth -> force) is learned from 3000
    excitation samples by a data transition matrix with history ``t_ini``;
    ``mass`` is the lander's mass (kg).
    """
    data = StandardLinearSolid().excitation_data(3000, dt)  # depth -> force, measured
    surface = DataTransitionMatrix.fit(data, t_ini, N, lambda_g=1e-3, lambda_y=1.0)
    mpc = HybridMPC(horizon=N, modes=("air", "contact"), dt=dt)
    z, v = mpc.state("z"), mpc.state("v")  # height above the undeformed surface (m), velocity
    u = mpc.input("u", lb=0.0, ub=40.0)  # thrust (N)
    F, d, Fs = (mpc.auxiliary(name) for name in ("F", "d", "Fs"))
    x0, z_ref = mpc.parameter("x0", dim=2), mpc.parameter("z_ref", steps=N + 1)
    mpc.constrain(z[1:] == z[:-1] + dt * v[:-1])
    mpc.constrain(v[1:] == v[:-1] + dt * ((u + F) / mass - 9.81))
    mpc.constrain(hstack([z[:1], v[:1]]) == x0)
    mpc.constrain(F == 0, when="air")
    mpc.constrain(d == 0, when="air")
    mpc.constrain(F == Fs, when="contact")
    mpc.constrain(d == -z[:-1], when="contact")  # indentation of the surface
    mpc.data_dynamics("surface", surface, inputs=[d], output=Fs)
    mpc.minimize(z - z_ref, 1e4)
    mpc.minimize(u, 1e-2)
    return mpc


if __name__ == "__main__":
    N, t_ini = 25, 10
    # or "daqp", "piqp", ...
    solver = MPCSolver(compile_problem(build_landing_mpc(N, t_ini)), "osqp")
    solver.set(x0=[0.05, -0.8], z_ref=np.full(N + 1, -0.01))
    solver.set({"surface.u_ini": np.zeros((t_ini, 1)), "surface.y_ini": np.zeros((t_ini, 1))})
    solution = solver.solve(schedule=["air"] * 6 + ["contact"] * (N - 6))
    print(solution.status, f"{solution.total_time * 1e3:.2f} ms", solution["u"].ravel().round(1))
