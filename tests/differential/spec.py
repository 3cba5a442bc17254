"""Random hybrid MPC problems as plain data, drawn by hypothesis strategies.

A :class:`ProblemSpec` holds everything a problem is made of: dimensions,
dynamics, the constraints of each mode, costs, the optional data blocks (a
data transition matrix and a DeePC block, both from simulated LTI data), the
parameter values and the mode schedules to solve under. Strategies draw the
structure and the numbers themselves (never a seed), so a failing example
shrinks towards fewer states, steps, modes and features.

Problem family (``x`` states, ``u`` inputs, ``y`` one auxiliary force):

* dynamics ``x[k+1] = A x[k] + B u[k] + e y[k]``, ``x[0] = x0`` (parameter);
* optional always-on boxes on ``x`` (every step, ``x0`` included) and ``u``;
* per mode: one of ``y == 0``, ``y == w`` (the data block's output),
  ``y == k' x[k] + r`` or nothing (``y`` free, penalised); optionally the cap
  ``u[k, c] <= umax[c]`` (parameter ``umax``), the floor
  ``x[k, 0] >= xmin`` on steps ``1..N`` (parameter ``xmin``, rows referring to
  step ``min(k, N - 1)``), and a mixed row ``a' x[k] + b' u[k] <= h``;
* costs ``||x - x_ref||_Q``, ``||u||_R``, ``wy ||y||^2`` (weights may be zero:
  signals without a cost make ``P`` singular);
* data block ``w = G_future [x[k or k + 1, 0]?; u[k, channels]] + G_ini history``;
* DeePC block on ``u[:Nd, 0]`` and an output ``v`` (``Nd`` steps) with a cost
  ``wv ||v - v_ref||^2``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

COUPLINGS = ("zero", "data", "affine", "free")
SCHEDULE_KINDS = ("random", "constant", "alternating")


#: Drawn numbers are multiples of 1/GRID: shrinking then ends at exact zeros and
#: simple fractions, never at a 1e-12 that makes the problem degenerate (an input
#: acting through a gain of 1e-12 has optimal values of 1e12).
GRID = 64


def grid_floats(low: float, high: float) -> st.SearchStrategy[float]:
    """Multiples of 1/:data:`GRID` in ``[low, high]`` (shrinking towards zero)."""
    return st.integers(round(low * GRID), round(high * GRID)).map(lambda k: k / GRID)


def grid_array(shape: tuple[int, ...], low: float, high: float) -> st.SearchStrategy[np.ndarray]:
    """Arrays of ``shape`` with every entry drawn by :func:`grid_floats`."""
    # every entry drawn (no fill value): repeated entries would make data unexciting
    return hnp.arrays(np.float64, shape, elements=grid_floats(low, high), fill=st.nothing())


@dataclass(frozen=True)
class LtiData:
    """Simulated data of a random LTI system (zero initial state, one output).

    Attributes
    ----------
    a : numpy.ndarray, shape (nd, nd)
    b : numpy.ndarray, shape (nd, m)
    c : numpy.ndarray, shape (nd,)
    u : numpy.ndarray, shape (T, m)
        Input samples.
    """

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    u: np.ndarray

    def outputs(self) -> np.ndarray:
        """The output samples, shape (T, 1), simulated step by step."""
        state = np.zeros(self.a.shape[0])
        y = np.empty((self.u.shape[0], 1))
        for k, u in enumerate(self.u):
            y[k, 0] = self.c @ state
            state = self.a @ state + self.b @ u
        return y


@dataclass(frozen=True)
class ModeSpec:
    """The constraints active in one mode (see the module docstring)."""

    coupling: str
    k: np.ndarray
    r: float
    cap_channel: int | None
    floor: bool
    mixed: tuple[np.ndarray, np.ndarray, float] | None


@dataclass(frozen=True)
class DataBlockSpec:
    """A data transition matrix block driven by input channels and optionally a state.

    ``state_input`` is ``None``, ``"current"`` (``x[:-1, 0]``, the state at each
    step) or ``"next"`` (``x[1:, 0]``: the predictor then couples the outputs
    with later states, which makes eliminating the states ill-conditioned).
    """

    data: LtiData
    t_ini: int
    state_input: str | None
    channels: tuple[int, ...]
    lambda_g: float
    lambda_y: float
    u_ini: np.ndarray
    y_ini: np.ndarray


@dataclass(frozen=True)
class DeepcSpec:
    """A DeePC block over the first ``steps`` inputs ``u[:, 0]``."""

    data: LtiData
    t_ini: int
    steps: int
    lambda_g: float
    lambda_y: float
    weight: float
    v_ref: float
    u_ini: np.ndarray
    y_ini: np.ndarray


@dataclass(frozen=True)
class ProblemSpec:
    """One random hybrid problem with its parameter values and schedules."""

    horizon: int
    A: np.ndarray
    B: np.ndarray
    e: np.ndarray
    x_box: tuple[np.ndarray, np.ndarray] | None
    u_box: tuple[np.ndarray, np.ndarray] | None
    modes: tuple[ModeSpec, ...]
    q: np.ndarray
    r: np.ndarray
    wy: float
    x0: np.ndarray
    x_ref: np.ndarray
    umax: np.ndarray
    xmin: float
    data_block: DataBlockSpec | None
    deepc: DeepcSpec | None
    schedules: tuple[tuple[int, ...], ...] = field(default=())

    @property
    def nx(self) -> int:
        return self.A.shape[0]

    @property
    def nu(self) -> int:
        return self.B.shape[1]

    @property
    def mode_names(self) -> tuple[str, ...]:
        return tuple(f"m{index}" for index in range(len(self.modes)))

    def describe(self) -> str:
        """A one-line summary (dimensions and features) for logs."""
        features = [
            f"nx={self.nx}",
            f"nu={self.nu}",
            f"N={self.horizon}",
            f"modes={[mode.coupling for mode in self.modes]}",
        ]
        if self.data_block is not None:
            features.append("data_dynamics")
        if self.deepc is not None:
            features.append(f"deepc(Nd={self.deepc.steps})")
        if self.x_box is not None:
            features.append("x_box")
        if self.u_box is not None:
            features.append("u_box")
        caps = [index for index, mode in enumerate(self.modes) if mode.cap_channel is not None]
        if caps:
            features.append(f"caps_in={caps}")
        return " ".join(features)


@st.composite
def lti_data(draw: st.DrawFn, m: int, samples: int) -> LtiData:
    """A random LTI system (1-3 states, stable) and its input samples."""
    nd = draw(st.integers(1, 3))
    a = draw(grid_array((nd, nd), -0.9, 0.9))
    radius = max(abs(np.linalg.eigvals(a)))
    if radius > 0.9:
        a = a * (0.9 / radius)
    b = draw(grid_array((nd, m), -1.0, 1.0))
    c = draw(grid_array((nd,), -1.0, 1.0))
    u = draw(grid_array((samples, m), -1.0, 1.0))
    return LtiData(a, b, c, u)


@st.composite
def mode_specs(draw: st.DrawFn, nx: int, nu: int, data: bool) -> ModeSpec:
    """The constraints of one mode."""
    couplings = COUPLINGS if data else tuple(c for c in COUPLINGS if c != "data")
    coupling = draw(st.sampled_from(couplings))
    mixed = None
    if draw(st.booleans()):
        mixed = (
            draw(grid_array((nx,), -1.0, 1.0)),
            draw(grid_array((nu,), -1.0, 1.0)),
            draw(grid_floats(-0.5, 2.0)),
        )
    return ModeSpec(
        coupling=coupling,
        k=draw(grid_array((nx,), -0.5, 0.5)),
        r=draw(grid_floats(-0.5, 0.5)),
        cap_channel=draw(st.none() | st.integers(0, nu - 1)),
        floor=draw(st.booleans()),
        mixed=mixed,
    )


def schedule_codes(kind: str, horizon: int, modes: int, first: int, steps: list[int]) -> tuple:
    """The mode indices of a schedule of ``kind`` (``steps`` used by ``random``)."""
    if kind == "constant":
        return (first,) * horizon
    if kind == "alternating":
        return tuple((first + k) % modes for k in range(horizon))
    return tuple(steps)


@st.composite
def schedules(draw: st.DrawFn, horizon: int, modes: int) -> tuple[int, ...]:
    """One schedule: random per step, all one mode, or alternating."""
    kind = draw(st.sampled_from(SCHEDULE_KINDS))
    first = draw(st.integers(0, modes - 1))
    steps = draw(st.lists(st.integers(0, modes - 1), min_size=horizon, max_size=horizon))
    return schedule_codes(kind, horizon, modes, first, steps)


@st.composite
def data_block_specs(draw: st.DrawFn, horizon: int, nu: int) -> DataBlockSpec:
    """A data transition matrix block with enough data for its order."""
    t_ini = draw(st.integers(1, 3))
    state_input = draw(st.sampled_from((None, "current", "next")))
    channels = tuple(sorted(draw(st.sets(st.integers(0, nu - 1), min_size=1, max_size=nu))))
    m = len(channels) + (state_input is not None)
    samples = (m + 1) * (t_ini + horizon) + 12
    return DataBlockSpec(
        data=draw(lti_data(m, samples)),
        t_ini=t_ini,
        state_input=state_input,
        channels=channels,
        lambda_g=draw(grid_floats(0.01, 2.0)),
        lambda_y=draw(grid_floats(0.1, 100.0)),
        u_ini=draw(grid_array((t_ini, m), -1.0, 1.0)),
        y_ini=draw(grid_array((t_ini, 1), -1.0, 1.0)),
    )


@st.composite
def deepc_specs(draw: st.DrawFn, horizon: int) -> DeepcSpec:
    """A DeePC block over at most 4 future steps."""
    t_ini = draw(st.integers(1, 3))
    steps = draw(st.integers(1, min(horizon, 4)))
    samples = 3 * (t_ini + steps) + 8
    return DeepcSpec(
        data=draw(lti_data(1, samples)),
        t_ini=t_ini,
        steps=steps,
        lambda_g=draw(grid_floats(0.01, 2.0)),
        lambda_y=draw(grid_floats(1.0, 1000.0)),
        weight=draw(grid_floats(0.1, 5.0)),
        v_ref=draw(grid_floats(-1.0, 1.0)),
        u_ini=draw(grid_array((t_ini, 1), -1.0, 1.0)),
        y_ini=draw(grid_array((t_ini, 1), -1.0, 1.0)),
    )


def _weights(shape: tuple[int, ...], high: float) -> st.SearchStrategy[np.ndarray]:
    """Nonnegative weights, some exactly zero (costs that leave a signal unpenalised)."""
    return hnp.arrays(
        np.float64, shape, elements=st.just(0.0) | grid_floats(0.01, high), fill=st.nothing()
    )


def _box(draw: st.DrawFn, dim: int, low: float, high: float) -> tuple[np.ndarray, np.ndarray]:
    lower = draw(grid_array((dim,), -high, -low))
    upper = draw(grid_array((dim,), low, high))
    return lower, upper


@st.composite
def problem_specs(
    draw: st.DrawFn,
    states: tuple[int, int] = (1, 4),
    inputs: tuple[int, int] = (1, 3),
    horizon: tuple[int, int] = (2, 15),
    max_schedules: int = 3,
) -> ProblemSpec:
    """A random hybrid problem (see the module docstring) with 1 to ``max_schedules`` schedules.

    ``states``, ``inputs`` and ``horizon`` are inclusive ranges.
    """
    nx = draw(st.integers(*states))
    nu = draw(st.integers(*inputs))
    n_modes = draw(st.integers(2, 3))
    horizon = draw(st.integers(*horizon))
    A = draw(grid_array((nx, nx), -1.0, 1.0))
    radius = max(abs(np.linalg.eigvals(A)))
    limit = draw(grid_floats(0.5, 1.1))
    if radius > limit:
        A = A * (limit / radius)
    B = draw(grid_array((nx, nu), -1.0, 1.0))
    data_block = draw(st.none() | data_block_specs(horizon, nu))
    deepc = draw(st.none() | deepc_specs(horizon))
    modes = tuple(draw(mode_specs(nx, nu, data_block is not None)) for _ in range(n_modes))
    return ProblemSpec(
        horizon=horizon,
        A=A,
        B=B,
        e=draw(grid_array((nx,), -1.0, 1.0)),
        x_box=_box(draw, nx, 0.5, 3.0) if draw(st.booleans()) else None,
        u_box=_box(draw, nu, 0.2, 2.0) if draw(st.booleans()) else None,
        modes=modes,
        q=draw(_weights((nx,), 5.0)),
        r=draw(_weights((nu,), 1.0)),
        wy=draw(st.just(0.0) | grid_floats(0.01, 1.0)),
        x0=draw(grid_array((nx,), -2.0, 2.0)),
        x_ref=draw(grid_array((horizon + 1, nx), -2.0, 2.0)),
        umax=draw(grid_array((nu,), -1.0, 2.0)),
        xmin=draw(grid_floats(-3.0, 1.0)),
        data_block=data_block,
        deepc=deepc,
        schedules=tuple(
            draw(st.lists(schedules(horizon, n_modes), min_size=1, max_size=max_schedules))
        ),
    )
