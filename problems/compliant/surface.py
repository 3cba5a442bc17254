"""A visco-elastic surface (standard linear solid) and random excitation data for it.

The surface force for an indentation ``d >= 0`` (m) is

    F = k_parallel d + f_m,      f_m' = k_maxwell d' - (k_maxwell / c_maxwell) f_m

(a spring in parallel with a Maxwell spring-damper branch): the force depends
on the indentation history, which a static spring-damper model cannot capture.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import Trajectory


@dataclass(frozen=True)
class StandardLinearSolid:
    """Parameters in N/m, N/m and N s/m."""

    k_parallel: float = 400.0
    k_maxwell: float = 900.0
    c_maxwell: float = 30.0

    def force(self, depth: FloatArray, rate: FloatArray, dt: float) -> FloatArray:
        """Surface force (N) for indentation ``depth`` (m) and its rate (m/s), shapes ``(T,)``.

        The Maxwell branch is integrated exactly over each step with the rate held.
        """
        decay = np.exp(-dt * self.k_maxwell / self.c_maxwell)
        maxwell = 0.0
        out = np.empty(depth.size)
        for k in range(depth.size):
            maxwell = decay * maxwell + (1.0 - decay) * self.c_maxwell * rate[k]
            out[k] = self.k_parallel * depth[k] + maxwell
        return out

    def excitation_data(self, steps: int, dt: float, seed: int = 0) -> Trajectory:
        """Random indentation data: input depth ``(T, 1)`` (m), output force ``(T, 1)`` (N).

        The rate is the backward difference of the depth, so the depth alone is
        the input (a rate channel would be a linear combination of depth samples
        and could not be persistently exciting on its own).
        """
        rng = np.random.default_rng(seed)
        depth = np.cumsum(rng.normal(0.0, 0.002, steps))
        rate = np.diff(depth, prepend=0.0) / dt
        return Trajectory(depth, self.force(depth, rate, dt), dt=dt)
