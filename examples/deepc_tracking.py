"""Classic DeePC tracks a set point on an LTI system known only from data.

A stable random system (3 states, 1 input, 1 output) is excited once with 120
random inputs; DeePC (``HybridMPC.deepc``: the Hankel coefficients ``g`` as
decision variables, regularised, with a slack on the measured history) then
drives its output to 1.0 in a receding-horizon loop on the true system. The
printed number is the output's distance from the set point at the end.

Run it with ``python examples/deepc_tracking.py``.
"""

import numpy as np

from hybrid_deepc import HybridMPC, MPCSolver
from hybrid_deepc.compile import compile_problem
from problems.lti.system import DiscreteLTI

T_INI, N, STEPS, TARGET = 4, 15, 60, 1.0
system = DiscreteLTI.random(n=3, m=1, p=1, seed=3, spectral_radius=0.8)
rng = np.random.default_rng(1)
data, _ = system.experiment(120, rng)  # noiseless: u (120, 1), y (120, 1)

mpc = HybridMPC(horizon=N)
u = mpc.input("u", lb=-2.0, ub=2.0)
y = mpc.auxiliary("y")
mpc.deepc("deepc", data, T_INI, inputs=u, outputs=y, lambda_g=1e-4, lambda_y=1e4)
y_ref = mpc.parameter("y_ref")
mpc.minimize(y - y_ref, 10.0)
mpc.minimize(u, 0.01)
solver = MPCSolver(compile_problem(mpc), "osqp", eps_abs=1e-7, eps_rel=1e-7)

x = np.zeros(system.n)
u_log, y_log = [np.zeros(1)] * T_INI, [np.zeros(1)] * T_INI
for _ in range(STEPS):
    solver.set(
        {
            "y_ref": [TARGET],
            "deepc.u_ini": np.array(u_log[-T_INI:]),
            "deepc.y_ini": np.array(y_log[-T_INI:]),
        }
    )
    solution = solver.solve()
    command = solution["u"][0] if solution.found else u_log[-1]  # hold on a failed solve
    y_log.append(system.C @ x + system.D @ command)
    x = system.A @ x + system.B @ command
    u_log.append(command)

print(
    f"DeePC: {solution.status}, {mpc.n_variables} variables; output after {STEPS} steps "
    f"{y_log[-1][0]:.4f} (target {TARGET}), error {abs(y_log[-1][0] - TARGET):.1e}"
)
