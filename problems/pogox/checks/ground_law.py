"""How far the leg force the loop meets is from a spring-damper, in the range the loop uses.

The conventional model is ``F = -k d - c d' + F0``: affine in the body's
height and velocity. On the contact samples of closed-loop logs (the true leg
force ``force_true`` against the true ``z`` and ``zdot``), least squares fits

* the best affine law in ``(z, zdot)`` (the offset spring-damper's form, but
  fitted on the loop's own samples: the best any spring-damper can do there),
* the best memoryless cubic in ``(z, zdot)`` (every monomial of degree <= 3),

and reports the NRMSE of each (RMSE over the range of the force, as
:func:`problems.pogox.checks.predict.nrmse`). The affine law's excess over the
cubic is the nonlinearity of the ground in that range; what the cubic leaves
is memory (a surface still moving, a volume still recovering) and noise. The
spans of height and velocity in contact say what range that is.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from hybrid_deepc.errors import DataError


def contact_samples(logs: Iterable[dict[str, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """The contact samples of several logs: ``(z, zdot)`` of shape (n, 2) and the force (n,)."""
    states, forces = [np.empty((0, 2))], [np.empty(0)]
    for log in logs:
        contact = log["contact"].astype(bool)
        force = log["force_true"].astype(float)
        keep = contact & np.isfinite(force)
        states.append(np.column_stack([log["z"][keep], log["zdot"][keep]]).astype(float))
        forces.append(force[keep])
    return np.concatenate(states), np.concatenate(forces)


def monomials(states: np.ndarray, degree: int) -> np.ndarray:
    """Every monomial ``z^i zdot^j``, ``i + j <= degree``, of the standardised states: (n, terms).

    Standardising (centre, unit deviation) keeps the least-squares problem well
    conditioned; it spans the same polynomials.
    """
    spread = states.std(axis=0)
    scaled = (states - states.mean(axis=0)) / np.where(spread > 0, spread, 1.0)
    z, v = scaled[:, 0], scaled[:, 1]
    return np.column_stack(
        [z**i * v ** (total - i) for total in range(degree + 1) for i in range(total + 1)]
    )


def fit_nrmse(states: np.ndarray, force: np.ndarray, degree: int) -> float:
    """NRMSE of the least-squares polynomial of ``degree`` in ``(z, zdot)`` on these samples."""
    features = monomials(states, degree)
    coefficients, *_ = np.linalg.lstsq(features, force, rcond=None)
    residual = features @ coefficients - force
    return float(np.sqrt(np.mean(residual**2)) / np.ptp(force))


def ground_law(logs: Iterable[dict[str, np.ndarray]]) -> dict[str, float]:
    """The affine and cubic fits' NRMSE and the contact range of these logs.

    Returns
    -------
    dict
        ``affine_nrmse``, ``cubic_nrmse`` (dimensionless), ``samples``,
        ``height_span_mm`` (the span of ``z`` in contact), ``velocity_span_mps``
        and ``force_span_n``.

    Raises
    ------
    DataError
        With fewer contact samples than the cubic has terms (10) or a constant force.
    """
    states, force = contact_samples(logs)
    if force.size < 10 or np.ptp(force) <= 0:
        raise DataError(
            f"the ground-law fit needs at least 10 contact samples with a force range, "
            f"got {force.size}"
        )
    return {
        "affine_nrmse": fit_nrmse(states, force, 1),
        "cubic_nrmse": fit_nrmse(states, force, 3),
        "samples": float(force.size),
        "height_span_mm": 1e3 * float(np.ptp(states[:, 0])),
        "velocity_span_mps": float(np.ptp(states[:, 1])),
        "force_span_n": float(np.ptp(force)),
    }
