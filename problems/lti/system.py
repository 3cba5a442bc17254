"""Random discrete-time LTI systems for demos and benchmarks."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal

from hybrid_deepc.arrays import FloatArray
from hybrid_deepc.data import Trajectory


@dataclass(frozen=True)
class DiscreteLTI:
    """``x+ = A x + B u``, ``y = C x + D u`` with sampling period ``dt`` (s).

    Attributes
    ----------
    A, B, C, D : numpy.ndarray
        Shapes ``(n, n)``, ``(n, m)``, ``(p, n)``, ``(p, m)``.
    dt : float
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    dt: float = 1.0

    @property
    def n(self) -> int:
        """State dimension."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Input dimension."""
        return self.B.shape[1]

    @property
    def p(self) -> int:
        """Output dimension."""
        return self.C.shape[0]

    @classmethod
    def random(
        cls, n: int, m: int, p: int, seed: int = 0, spectral_radius: float = 0.9
    ) -> DiscreteLTI:
        """A random stable system, redrawn until controllable and observable."""
        rng = np.random.default_rng(seed)
        while True:
            a = rng.standard_normal((n, n))
            a *= spectral_radius / max(abs(np.linalg.eigvals(a)))
            b = rng.standard_normal((n, m))
            c = rng.standard_normal((p, n))
            ctrb = np.hstack([np.linalg.matrix_power(a, k) @ b for k in range(n)])
            obsv = np.vstack([c @ np.linalg.matrix_power(a, k) for k in range(n)])
            if np.linalg.matrix_rank(ctrb) == n and np.linalg.matrix_rank(obsv) == n:
                return cls(a, b, c, np.zeros((p, m)))

    def simulate(self, u: FloatArray, x0: FloatArray) -> FloatArray:
        """Outputs ``(T, p)`` for inputs ``(T, m)`` from the initial state ``x0`` ``(n,)``."""
        _, y, _ = scipy.signal.dlsim((self.A, self.B, self.C, self.D, self.dt), u, x0=x0)
        return np.asarray(y).reshape(u.shape[0], self.p)

    def experiment(
        self, steps: int, rng: np.random.Generator, noise: float = 0.0
    ) -> tuple[Trajectory, FloatArray]:
        """A random-input experiment from a random initial state.

        Returns
        -------
        Trajectory
            Inputs and (noisy, standard deviation ``noise``) outputs.
        numpy.ndarray, shape (steps, p)
            The noiseless outputs.
        """
        u = rng.standard_normal((steps, self.m))
        clean = self.simulate(u, rng.standard_normal(self.n))
        noisy = clean + noise * rng.standard_normal(clean.shape)
        return Trajectory(u, noisy, dt=self.dt), clean
