"""Shared test fixtures: hypothesis profile, exact LTI reference systems, PogoX datasets.

The PogoX datasets are collected once per session, into folders of
``tmp_path_factory``; tests read them and must not write into them (a test
that needs to change a dataset collects its own under ``tmp_path``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.signal
from hypothesis import HealthCheck, settings

from tests.budget import DEFAULT_EXAMPLES

# derandomize: the examples are a fixed function of each test, so CI and every
# developer run the same cases (no flaky failures from a random draw); no
# example database, so a local failure cannot replay somewhere else.
settings.register_profile(
    "default",
    deadline=None,
    max_examples=DEFAULT_EXAMPLES,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow],
)
# `make test-fast` (--hypothesis-profile fast): the same cases, fewer of them (a test's
# own count is given through tests.budget.examples, which scales it to the profile)
settings.register_profile("fast", parent=settings.get_profile("default"), max_examples=10)
settings.load_profile("default")


class LTISystem:
    """A random stable, controllable and observable discrete-time LTI system.

    Simulation goes through :func:`scipy.signal.dlsim`, independent of the library.
    """

    def __init__(self, n: int, m: int, p: int, seed: int) -> None:
        rng = np.random.default_rng(seed)
        while True:
            a = rng.standard_normal((n, n))
            a *= 0.9 / max(abs(np.linalg.eigvals(a)))
            b = rng.standard_normal((n, m))
            c = rng.standard_normal((p, n))
            ctrb = np.hstack([np.linalg.matrix_power(a, k) @ b for k in range(n)])
            obsv = np.vstack([c @ np.linalg.matrix_power(a, k) for k in range(n)])
            if np.linalg.matrix_rank(ctrb) == n and np.linalg.matrix_rank(obsv) == n:
                break
        self.a, self.b, self.c = a, b, c
        self.d = np.zeros((p, m))
        self.n, self.m, self.p = n, m, p
        self.rng = rng

    def simulate(self, u: np.ndarray, x0: np.ndarray | None = None) -> np.ndarray:
        """Outputs ``(T, p)`` for inputs ``(T, m)`` from the initial state ``x0``."""
        x0 = self.rng.standard_normal(self.n) if x0 is None else x0
        _, y, _ = scipy.signal.dlsim((self.a, self.b, self.c, self.d, 1.0), u, x0=x0)
        return np.asarray(y).reshape(u.shape[0], self.p)


@pytest.fixture
def lti() -> LTISystem:
    """n=4, m=2, p=2 random LTI system."""
    return LTISystem(4, 2, 2, seed=7)


def _mattress_folder(factory: pytest.TempPathFactory, cycles: int) -> Path:
    from problems.pogox.data.collect import CollectionConfig, collect
    from problems.pogox.robot.terrains import make_terrain

    folder = factory.mktemp(f"mattress-{cycles}")
    collect(make_terrain("mattress"), CollectionConfig(cycles=cycles), out=folder, progress=False)
    return folder


@pytest.fixture(scope="session")
def mattress_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 7-cycle PD dataset on the mattress (one cycle per level 1.0 ... 1.6 m), on disk."""
    return _mattress_folder(tmp_path_factory, 7)


@pytest.fixture(scope="session")
def mattress_folder_14(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 14-cycle PD dataset on the mattress (two cycles per level), on disk."""
    return _mattress_folder(tmp_path_factory, 14)
