"""The PogoX MHE: its model against an ODE solve, exact recovery on model data, and
runs on the MuJoCo plant against the simulator's ground truth."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate

from hybrid_deepc.cli import main
from hybrid_deepc.estimation import MovingHorizonEstimator
from problems.pogox.checks.estimate import (
    BIAS_TOLERANCE,
    EstimationConfig,
    EstimationRun,
    replay,
    rmse,
    run_estimation,
)
from problems.pogox.estimation.mhe import BIAS, FORCE, PogoXEstimator
from problems.pogox.estimation.model import SENSOR_NOISE, MHETuning, pogox_model
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import MattressTerrain, make_terrain
from problems.pogox.types import PogoXError, VerticalMeasurement

ROBOT, SIM = RobotParams(), SimulationParams()
SHORT = EstimationConfig(cycles=3, heights=(1.1, 1.1))


@pytest.fixture(scope="module")
def recorded() -> EstimationRun:
    """A short PD-driven run on the mattress with the realistic sensors."""
    return run_estimation(MattressTerrain(), SHORT, progress=False)


def lost_readings(measurement: VerticalMeasurement) -> int:
    """The sensor channels of ``measurement`` that are NaN (height, velocity, accelerometer)."""
    return int(np.isnan([measurement.z, measurement.zdot, measurement.accel_z]).sum())


def test_discretisation_matches_an_ode_solve_with_a_linear_force() -> None:
    """One period of the continuous dynamics, thrust held, force ramping linearly."""
    model = pogox_model(ROBOT, SIM, MHETuning())
    A, B, d = model.linear.A, model.linear.B, model.linear.d
    m_b, M, g, dt = ROBOT.body_mass, ROBOT.mass, SIM.gravity, SIM.dt
    ramp = model.Q[:, FORCE] / model.Q[FORCE, FORCE]  # the force step's effect per newton
    for stance in (0.0, 1.0):
        u, F0, F1 = 7.0, 20.0, 35.0
        m_eff = m_b if stance else M

        def rhs(t: float, s: np.ndarray) -> list[float]:
            force = F0 + (F1 - F0) * t / dt  # noqa: B023
            return [s[1] / m_b, m_b * u / m_eff + force - m_b * g]  # noqa: B023

        x0 = np.array([0.45, -1.2, 0.3, F0])
        ode = scipy.integrate.solve_ivp(rhs, (0, dt), x0[:2], rtol=1e-12, atol=1e-14)
        predicted = A @ x0 + B @ [u * (1 - stance), u * stance] + d + ramp * (F1 - F0)
        np.testing.assert_allclose(predicted[:2], ode.y[:, -1], rtol=0, atol=1e-10)
        np.testing.assert_allclose(predicted[2:], [0.3, F1], atol=1e-12)
    # only the bias walk and the force step drive the bias and the force
    np.testing.assert_allclose(model.Q[BIAS], [0, 0, 0.01**2 * dt, 0], atol=1e-15)


def synthetic_hops(
    steps: int, seed: int, constant_thrust: float | None = None
) -> tuple[list[float | None], list[VerticalMeasurement], dict]:
    """Noiseless data of the estimator's own linear model: flights and half-sine stances.

    The interval into step ``k`` uses the contact of step ``k`` (as the estimator does);
    the accelerometer reads ``(u + F) / m_b + b`` with ``m_eff`` of that contact.
    """
    model = pogox_model(ROBOT, SIM, MHETuning())
    A, B, d = model.linear.A, model.linear.B, model.linear.d
    ramp = model.Q[:, FORCE] / model.Q[FORCE, FORCE]
    rng = np.random.default_rng(seed)
    k = np.arange(steps)
    phase = k % 60
    contact = (phase >= 30) & (phase < 50)
    force = np.where(contact, 40.0 * np.sin(np.pi * (phase - 29) / 21), 0.0)
    thrust = rng.uniform(2.0, 18.0, steps)
    if constant_thrust is not None:
        thrust[:] = constant_thrust
    x = np.array([0.8, -0.5, 0.0, 0.0])  # a zero bias: the prior is exact
    states, thrusts, measurements = [], [None], []
    for j in range(steps):
        if j:
            c = float(contact[j])
            u = thrust[j - 1]
            x = A @ x + B @ [u * (1 - c), u * c] + d + ramp * (force[j] - x[FORCE])
            thrusts.append(float(u))
        states.append(x.copy())
        m_eff = ROBOT.body_mass if contact[j] else ROBOT.mass
        applied = thrusts[-1] or 0.0
        accel = x[FORCE] / ROBOT.body_mass + x[BIAS] + applied / m_eff
        measurements.append(
            VerticalMeasurement(
                j * SIM.dt, x[0], x[1] / ROBOT.body_mass, bool(contact[j]), 0.0, accel
            )
        )
    return thrusts, measurements, {"x": np.array(states), "force": force, "contact": contact}


def test_exact_recovery_on_noiseless_data_of_the_same_model() -> None:
    """Stance with a constant force and bias: no process noise, so the window is exact."""
    model = pogox_model(ROBOT, SIM, MHETuning())
    linear = model.linear
    rng = np.random.default_rng(3)
    x = np.array([0.42, -0.8, 0.3, 12.0])
    states, inputs, ys = [x], [], []
    for _ in range(60):
        inputs.append(np.array([0.0, rng.uniform(0.0, 20.0)]))  # stance: u c
        x = linear.A @ x + linear.B @ inputs[-1] + linear.d
        states.append(x)
    for state in states:  # measured height, velocity, accelerometer; no open-switch channel
        ys.append(
            [state[0], state[1] / ROBOT.body_mass, state[3] / ROBOT.body_mass + state[2], np.nan]
        )
    tight = {"eps_abs": 1e-10, "eps_rel": 1e-10, "polishing": True, "max_iter": 50000}
    estimator = MovingHorizonEstimator(
        linear, 10, model.Q, model.R, x0=states[0], lower=[-np.inf, -np.inf, -np.inf, 0.0], **tight
    )
    results = [estimator.update(None, ys[0])]
    results += [estimator.update(u, y) for u, y in zip(inputs, ys[1:], strict=True)]
    assert [r.source for r in results[9:]] == ["mhe"] * 52
    np.testing.assert_allclose([r.x for r in results], states, rtol=1e-7, atol=1e-7)


def test_the_estimator_tracks_noiseless_hops_of_its_own_model() -> None:
    """Flights and stances through PogoXEstimator: the measurement shift by the thrust, the
    split input and the reported leg force against data made with the model's matrices.

    The force steps are process noise, so the window trades them against the (zero)
    residuals: the estimates are exact up to the noise-weight ratio, not to round-off.
    """
    thrusts, measurements, truth = synthetic_hops(200, seed=4)
    estimator = PogoXEstimator(ROBOT, SIM, MHETuning(window=8), "osqp")  # eps 1e-7, checked
    states = [estimator.update(u, m) for u, m in zip(thrusts, measurements, strict=True)]
    x = truth["x"]
    sources = [s.source for s in states]
    first = sources.index("mhe")  # once the prior's bias uncertainty has been worked off
    assert 7 <= first < 40 and set(sources[first:]) == {"mhe"}
    np.testing.assert_allclose([s.z for s in states], x[:, 0], atol=1e-7)
    np.testing.assert_allclose([s.zdot for s in states], x[:, 1], atol=1e-5)
    np.testing.assert_allclose([s.momentum for s in states], x[:, 1], atol=1e-5)
    np.testing.assert_allclose([s.interaction_force for s in states], truth["force"], atol=1e-3)
    np.testing.assert_allclose([s.bias for s in states], 0.0, atol=1e-4)
    # the reported leg force carries the foot's inertial load in flight
    flight = ~truth["contact"][1:]
    load = ROBOT.foot_mass / ROBOT.mass * np.array(thrusts[1:])
    leg_force = np.array([s.force for s in states[1:]])
    np.testing.assert_allclose(leg_force[flight], -load[flight], atol=1e-3)
    assert estimator.skipped_measurements == 0 and estimator.rejected_readings == 0


def test_a_repeated_measurement_and_a_missing_period_over_a_link() -> None:
    """Same samples as above with a constant thrust; the link repeats sample 60 and loses 120."""
    thrusts, measurements, truth = synthetic_hops(200, seed=5, constant_thrust=9.0)
    estimator = PogoXEstimator(ROBOT, SIM, MHETuning(window=8), "osqp")  # eps 1e-7, checked
    states = {}
    for k, (thrust, measurement) in enumerate(zip(thrusts, measurements, strict=True)):
        if k == 120:
            continue  # lost on the link: the next measurement comes two periods later
        states[k] = estimator.update(thrust, measurement)
        if k == 60:
            again = estimator.update(thrust, measurement)  # delivered twice
            assert again == states[60]
    assert estimator.repeated_measurements == 1 and estimator.missed_periods == 1
    x = truth["x"]
    after = [k for k in states if k > 120]
    np.testing.assert_allclose([states[k].z for k in after], x[after, 0], atol=1e-6)
    np.testing.assert_allclose([states[k].zdot for k in after], x[after, 1], atol=1e-4)
    assert len(estimator.history().time) == len(states) + 1


def test_pd_run_on_the_mattress_meets_the_goals(recorded: EstimationRun) -> None:
    report = recorded.report
    assert recorded.goals_missed() == []
    assert report.force_rmse_n <= 0.1 * report.force_peak_n
    assert report.force_peak_n > 40.0  # real stances were estimated
    assert report.height_rmse_m <= 2e-3
    assert report.velocity_rmse_mps < 0.05
    assert report.bias_error < BIAS_TOLERANCE  # from an initial error of 0.3 m/s^2
    assert recorded.bias_error_late < BIAS_TOLERANCE
    est, truth = recorded.estimates, recorded.truth
    stance = est.contact
    assert rmse(est.force[stance], truth.leg_force[stance]) < 0.02 * report.force_peak_n


def test_force_estimate_is_never_negative(recorded: EstimationRun) -> None:
    est = recorded.estimates
    assert est.interaction_force.min() >= 0.0
    assert (est.interaction_force[~est.contact] < 3.0).all()  # no interaction force in flight
    assert est.interaction_force[est.contact].max() > 40.0
    assert set(est.source) == {"kalman", "mhe"}


def test_lost_readings_are_counted_and_the_estimate_coasts(recorded: EstimationRun) -> None:
    lost = sum(lost_readings(m) for m in recorded.measurements)
    assert recorded.report.skipped_measurements == lost > 0
    # a 40 ms motion-capture outage in the middle of a stance, on top of the dropouts
    stance = np.flatnonzero(recorded.estimates.contact)
    outage = range(stance[5], stance[5] + 8)
    measurements = [
        dataclasses.replace(m, z=np.nan) if k in outage else m
        for k, m in enumerate(recorded.measurements)
    ]
    estimator = PogoXEstimator()
    replay(estimator, recorded.thrusts, measurements)
    est = estimator.history()
    newly_lost = sum(not np.isnan(recorded.measurements[k].z) for k in outage)
    assert estimator.skipped_measurements == lost + newly_lost
    assert np.isfinite([est.z, est.zdot, est.force, est.bias]).all()
    truth = recorded.truth
    window = list(outage)
    assert np.abs(est.z[window] - truth.z[window]).max() < 3e-3
    assert rmse(est.force, truth.leg_force) < 0.1 * recorded.report.force_peak_n


def test_heavy_dropouts_on_the_plant_path_are_skipped() -> None:
    noise = dataclasses.replace(SENSOR_NOISE, dropout=0.2)
    run = run_estimation(MattressTerrain(), dataclasses.replace(SHORT, noise=noise), False)
    lost = sum(lost_readings(m) for m in run.measurements)
    assert run.report.skipped_measurements == lost
    assert lost > 0.3 * len(run.measurements)
    assert run.failed_solves == 0
    start = next(k for k, m in enumerate(run.measurements) if np.isfinite(m.z))
    assert rmse(run.estimates.z[start:], run.truth.z[start:]) < 2e-3  # before: the prior
    assert run.report.force_rmse_n < 0.1 * run.report.force_peak_n


def test_a_leg_stop_impact_in_flight_is_rejected_not_absorbed_by_the_bias(
    recorded: EstimationRun,
) -> None:
    flight = np.flatnonzero(~recorded.estimates.contact)
    spike = int(flight[len(flight) // 2])
    measurements = list(recorded.measurements)
    measurements[spike] = dataclasses.replace(
        measurements[spike], accel_z=measurements[spike].accel_z - 30.0
    )
    baseline, gated = PogoXEstimator(), PogoXEstimator()
    replay(baseline, recorded.thrusts, recorded.measurements)
    replay(gated, recorded.thrusts, measurements)
    assert gated.rejected_readings == baseline.rejected_readings + 1
    drift = np.abs(gated.history().bias - baseline.history().bias).max()
    assert drift < 0.01
    ungated = PogoXEstimator(tuning=MHETuning(impact_gate=1e6))
    replay(ungated, recorded.thrusts, measurements)
    assert np.abs(ungated.history().bias - baseline.history().bias).max() > 10 * drift


@pytest.mark.integration
def test_estimate_command_prints_the_figures(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["pogox", "estimate", "--cycles", "3", "--heights", "1.1", "--seed", "2"]
    status = main([*args, "--out", str(tmp_path), "--json"])
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report) == {
        "terrain",
        "force_rmse_n",
        "force_peak_n",
        "height_rmse_m",
        "velocity_rmse_mps",
        "bias_error",
        "skipped_measurements",
        "update_us",
    }
    assert report["terrain"] == "mattress"
    assert set(report["update_us"]) == {"p50", "p95"}
    assert report["force_rmse_n"] <= 0.1 * report["force_peak_n"]
    assert report["height_rmse_m"] <= 2e-3
    assert (tmp_path / "estimates.png").stat().st_size > 0
    assert json.loads((tmp_path / "summary.json").read_text())["goals_missed"] == []


def test_runs_are_reproducible_from_the_seed(recorded: EstimationRun) -> None:
    again = run_estimation(MattressTerrain(), SHORT, progress=False)
    np.testing.assert_array_equal(again.estimates.force, recorded.estimates.force)
    np.testing.assert_array_equal(again.truth.z, recorded.truth.z)
    other = run_estimation(MattressTerrain(), dataclasses.replace(SHORT, seed=1), False)
    assert not np.array_equal(other.estimates.z[:50], recorded.estimates.z[:50])


def test_update_arguments_are_checked() -> None:
    estimator = PogoXEstimator()
    first = VerticalMeasurement(0.0, 1.0, 0.0, False, 0.0, 0.0)
    with pytest.raises(PogoXError, match="first measurement after a reset takes thrust=None"):
        estimator.update(5.0, first)
    estimator.update(None, first)
    with pytest.raises(PogoXError, match="thrust applied is required"):
        estimator.update(None, first)
    with pytest.raises(PogoXError, match="thrust must be finite"):
        estimator.update(np.nan, first)
    with pytest.raises(PogoXError, match="window must be an integer >= 2"):
        MHETuning(window=1)
    with pytest.raises(PogoXError, match="accel_std must be a positive number"):
        MHETuning(accel_std=0.0)


@pytest.mark.integration
def test_benchmark_replays_the_same_run_on_each_backend(tmp_path: Path) -> None:
    options = ["--cycles", "5", "--warmup", "20", "--repeats", "2", "--out", str(tmp_path)]
    status = main(["bench-mhe", "--backends", "osqp", "piqp", *options])
    assert status == 0
    rows = json.loads((tmp_path / "mhe.json").read_text())
    assert [row["backend"] for row in rows] == ["osqp", "piqp"]
    assert all(row["updates"] >= 200 and row["failed_solves"] == 0 for row in rows)
    assert all(row["min_update_p50_us"] <= row["update_p50_us"] for row in rows)
    assert rows[0]["force_rmse_n"] == pytest.approx(rows[1]["force_rmse_n"], rel=1e-2)
    assert rows[0]["setups"] == 1  # OSQP only updates vectors, whatever the lost readings
    assert (tmp_path / "mhe_update.png").stat().st_size > 0


def test_an_estimator_without_history_estimates_the_same() -> None:
    kept, bare = PogoXEstimator(), PogoXEstimator(keep_history=False)
    with make_plant(RobotParams(), make_terrain("rigid"), SimulationParams()) as plant:
        measurement = VerticalMeasurement.of(plant.reset({"z": 1.2}, seed=0))
        states = [(kept.update(None, measurement), bare.update(None, measurement))]
        for _ in range(60):
            plant.step(3.0)
            measurement = VerticalMeasurement.of(plant.observe())
            states.append((kept.update(3.0, measurement), bare.update(3.0, measurement)))
    assert all(a == b for a, b in states)
    assert len(kept.history().time) == len(states)
    with pytest.raises(PogoXError, match="keeps no history"):
        bare.history()
