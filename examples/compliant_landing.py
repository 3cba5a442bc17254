"""A mass lands on a visco-elastic surface: one hybrid data-driven MPC, four QP solvers.

The MPC of ``problems/compliant/landing.py`` (modes ``air`` and ``contact``;
the surface force predicted by a data transition matrix fitted on measured
indentation data) is solved once for a touchdown after 6 steps on each native
backend at its default settings. The objectives agree to the solvers'
tolerances (OSQP's default ``eps = 1e-3`` leaves it about 1e-3 below the
others, relative).

Run it with ``python examples/compliant_landing.py``.
"""

import numpy as np

from hybrid_deepc import MPCSolver
from hybrid_deepc.compile import compile_problem
from problems.compliant.landing import build_landing_mpc

N, T_INI = 25, 10
compiled = compile_problem(build_landing_mpc(N, T_INI))
values = {
    "x0": [0.05, -0.8],  # 5 cm above the surface, falling at 0.8 m/s
    "z_ref": np.full(N + 1, -0.01),  # rest 1 cm deep in the surface
    "surface.u_ini": np.zeros((T_INI, 1)),  # no contact in the last T_INI steps
    "surface.y_ini": np.zeros((T_INI, 1)),
}
schedule = ["air"] * 6 + ["contact"] * (N - 6)
print(f"QP: {compiled.n} variables, {compiled.m} rows")
for name in ("osqp", "clarabel", "piqp", "daqp"):
    solver = MPCSolver(compiled, name)  # DAQP takes the condensed form, the others the sparse
    solution = solver.solve(schedule=schedule, parameters=values)
    thrust = solution["u"].ravel()
    print(
        f"{name:>8} ({solver.form}): {solution.status}, objective {solution.objective:.4f}, "
        f"thrust at touchdown {thrust[6]:.2f} N, {solution.total_time * 1e3:.2f} ms"
    )
