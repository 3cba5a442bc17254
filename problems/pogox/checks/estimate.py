"""The estimation check: the PogoX MHE in the loop of a PD-driven hopping run.

The check (``hybrid-deepc pogox estimate``) hops PogoX on a terrain (``mattress`` by
default) with realistic sensors (:data:`~problems.pogox.estimation.model.SENSOR_NOISE`:
1 mm motion capture, a noisy and biased accelerometer, 1 % lost readings)
under the data-collection PD height controller, which is fed the estimator's
height and velocity (so the estimator is in the loop, as it is for DAPC).
It compares the estimates with the simulator's ground truth:

* force RMSE of :attr:`PogoXState.force` against ``GroundTruth.leg_force``
  over the whole run, with the goal ``<= 10 %`` of the peak force;
* height RMSE against the true height, goal ``<= 2 mm``; velocity RMSE;
* bias error ``|b_est - b_true|`` at the end, and its largest value over the
  second half of the run, which must stay within :data:`BIAS_TOLERANCE`
  (the bias has converged);
* the lost readings skipped, and the wall time of each estimator update
  (window shift, parameter update, solve) after the window has filled.

The run is a pure function of its configuration and seed (the timings aside).
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from hybrid_deepc.plants.base import GroundTruth
from hybrid_deepc.plants.mujoco import MeasurementNoise
from hybrid_deepc.timing import percentiles
from problems.pogox.control.pd import PDGains, PDHeightController, height_schedule
from problems.pogox.estimation.mhe import EstimateHistory, PogoXEstimator
from problems.pogox.estimation.model import SENSOR_NOISE, MHETuning
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import Terrain
from problems.pogox.types import PogoXError, VerticalMeasurement

#: Largest bias error (m/s^2) allowed over the second half of a run: a sixth
#: of the sensor's initial bias in :data:`SENSOR_NOISE`.
BIAS_TOLERANCE = 0.05
#: Goals of the issue: force RMSE as a fraction of the peak force, height RMSE (m).
FORCE_GOAL, HEIGHT_GOAL = 0.10, 2e-3


@dataclass(frozen=True)
class EstimationConfig:
    """What to run.

    Attributes
    ----------
    cycles : int
        Hop cycles (apex to apex) of the PD controller.
    heights : tuple of float
        Lowest and highest apex-target level (m), visited in ascending blocks.
    height_step : float
        Spacing of the levels (m).
    seed : int
        Seed of the sensor noise, bias walk and dropouts.
    noise : MeasurementNoise
    tuning : MHETuning
    solver : str
        Backend of the estimator's QP.
    max_cycle_time : float
        A cycle that has not reached its apex after this long (s) aborts the run.
    """

    cycles: int = 8
    heights: tuple[float, float] = (1.0, 1.4)
    height_step: float = 0.1
    seed: int = 0
    noise: MeasurementNoise = SENSOR_NOISE
    tuning: MHETuning = field(default_factory=MHETuning)
    solver: str = "osqp"
    max_cycle_time: float = 5.0


@dataclass(frozen=True)
class EstimationReport:
    """The figures of the check (the JSON of ``pogox estimate --json``).

    Attributes
    ----------
    terrain : str
    force_rmse_n, force_peak_n : float
        Force RMSE and the peak true leg force (N).
    height_rmse_m : float
    velocity_rmse_mps : float
    bias_error : float
        ``|b_est - b_true|`` at the last step (m/s^2).
    skipped_measurements : int
        Lost height and accelerometer readings that were skipped.
    update_us : dict
        ``p50`` and ``p95`` of the update wall time (us).
    """

    terrain: str
    force_rmse_n: float
    force_peak_n: float
    height_rmse_m: float
    velocity_rmse_mps: float
    bias_error: float
    skipped_measurements: int
    update_us: dict[str, float]


@dataclass(frozen=True)
class TrueSignals:
    """Simulator ground truth at every measurement, arrays of shape (T,).

    Attributes
    ----------
    time, z, zdot, leg_force, accel_bias : numpy.ndarray
        (s, m, m/s, N, m/s^2).
    """

    time: np.ndarray
    z: np.ndarray
    zdot: np.ndarray
    leg_force: np.ndarray
    accel_bias: np.ndarray

    @classmethod
    def of(cls, truths: list[GroundTruth]) -> TrueSignals:
        """The signals of a run's ground truth, one :class:`GroundTruth` per measurement."""
        return cls(
            *(
                np.array([getattr(t, name) for t in truths])
                for name in ("time", "z", "zdot", "leg_force", "accel_bias")
            )
        )


@dataclass(frozen=True)
class EstimationRun:
    """Everything :func:`run_estimation` recorded.

    Attributes
    ----------
    report : EstimationReport
    estimates : EstimateHistory
    truth : TrueSignals
    thrusts : list of float or None
        Thrust held before each measurement (N); None before the first.
    measurements : list of VerticalMeasurement
        What the sensors reported (NaN where a reading was lost).
    update_seconds : numpy.ndarray, shape (T,)
        Wall time of each estimator update (s).
    bias_error_late : float
        Largest ``|b_est - b_true|`` over the second half of the run (m/s^2).
    failed_solves : int
        Updates whose QP failed (Kalman fallback).
    rejected_readings : int
        Flight accelerometer readings rejected as leg-stop impacts.
    force_rmse_stance_n : float
        Force RMSE over the samples with the contact switch closed (N).
    window : int
        Window length of the estimator.
    """

    report: EstimationReport
    estimates: EstimateHistory
    truth: TrueSignals
    thrusts: list[float | None]
    measurements: list[VerticalMeasurement]
    update_seconds: np.ndarray
    bias_error_late: float
    failed_solves: int
    rejected_readings: int
    force_rmse_stance_n: float
    window: int

    def goals_missed(self) -> list[str]:
        """The issue's goals this run misses (empty when all hold)."""
        report, missed = self.report, []
        if report.force_rmse_n > FORCE_GOAL * report.force_peak_n:
            missed.append(
                f"force RMSE {report.force_rmse_n:.2f} N > {FORCE_GOAL:.0%} of the "
                f"{report.force_peak_n:.1f} N peak"
            )
        if report.height_rmse_m > HEIGHT_GOAL:
            missed.append(f"height RMSE {1e3 * report.height_rmse_m:.2f} mm > 2 mm")
        if self.bias_error_late > BIAS_TOLERANCE:
            missed.append(
                f"bias error up to {self.bias_error_late:.3f} m/s^2 over the second half "
                f"> {BIAS_TOLERANCE} m/s^2 (not converged)"
            )
        if self.failed_solves:
            missed.append(f"{self.failed_solves} estimator solves failed")
        return missed


def rmse(estimate: np.ndarray, truth: np.ndarray) -> float:
    """Root mean square of ``estimate - truth``."""
    return float(np.sqrt(np.mean((estimate - truth) ** 2)))


def update_percentiles(seconds: np.ndarray) -> dict[str, float]:
    """``p50`` and ``p95`` of update durations, in microseconds."""
    summary = percentiles(np.asarray(seconds) * 1e6)
    return {"p50": summary["p50"], "p95": summary["p95"]}


def run_estimation(
    terrain: Terrain,
    config: EstimationConfig | None = None,
    robot: RobotParams | None = None,
    sim: SimulationParams | None = None,
    progress: bool = True,
) -> EstimationRun:
    """Hop under the PD controller fed by the estimator and score the estimates.

    Parameters
    ----------
    terrain : Terrain
    config : EstimationConfig, optional
    robot, sim : optional
        Robot and simulation parameters (defaults if omitted), shared by the
        plant and the estimator's model.
    progress : bool
        Show a progress bar over the cycles.

    Returns
    -------
    EstimationRun

    Raises
    ------
    PogoXError
        When a cycle does not reach its apex in time (the estimate misled the
        controller) or the schedule is bad.
    """
    config = config or EstimationConfig()
    robot, sim = robot or RobotParams(), sim or SimulationParams()
    _, targets = height_schedule(config.cycles, *config.heights, config.height_step)
    controller = PDHeightController(
        PDGains(), robot.mass, sim.gravity, (robot.thrust_min, robot.thrust_max(sim.gravity))
    )
    estimator = PogoXEstimator(robot, sim, config.tuning, config.solver)
    thrusts: list[float | None] = []
    measurements: list[VerticalMeasurement] = []
    truths: list[GroundTruth] = []
    seconds: list[float] = []
    max_steps = round(config.max_cycle_time / sim.dt)
    thrust: float | None = None
    cycle = steps = 0
    bar = tqdm(
        total=config.cycles, desc=f"estimate {terrain.name}", unit="cycle", disable=not progress
    )
    with make_plant(robot, terrain, sim, config.noise) as plant, bar:
        first = plant.reset({"z": float(targets[0])}, seed=config.seed)
        measurement = VerticalMeasurement.of(first)
        while True:
            thrusts.append(thrust)
            measurements.append(measurement)
            truths.append(plant.ground_truth())
            start = time.perf_counter()
            state = estimator.update(thrust, measurement)
            seconds.append(time.perf_counter() - start)
            seen = dataclasses.replace(measurement, z=state.z, zdot=state.zdot)
            if thrust is None:
                controller.reset(seen, float(targets[0]))
            output = controller.update(seen)
            if output.apex:
                cycle, steps = cycle + 1, 0
                bar.update()
                if cycle == config.cycles:
                    break
                controller.set_target(float(targets[cycle]))
            steps += 1
            if steps > max_steps:
                raise PogoXError(
                    f"cycle {cycle} did not reach its apex within {config.max_cycle_time} s"
                )
            plant.step(output.thrust)
            thrust = output.thrust
            measurement = VerticalMeasurement.of(plant.observe())
    return _score(
        terrain.name,
        estimator,
        estimator.history(),
        TrueSignals.of(truths),
        thrusts,
        measurements,
        np.array(seconds),
    )


def _score(
    terrain: str,
    estimator: PogoXEstimator,
    estimates: EstimateHistory,
    truth: TrueSignals,
    thrusts: list[float | None],
    measurements: list[VerticalMeasurement],
    update_seconds: np.ndarray,
) -> EstimationRun:
    bias_error = np.abs(estimates.bias - truth.accel_bias)
    window = estimator.tuning.window
    report = EstimationReport(
        terrain=terrain,
        force_rmse_n=rmse(estimates.force, truth.leg_force),
        force_peak_n=float(truth.leg_force.max()),
        height_rmse_m=rmse(estimates.z, truth.z),
        velocity_rmse_mps=rmse(estimates.zdot, truth.zdot),
        bias_error=float(bias_error[-1]),
        skipped_measurements=estimator.skipped_measurements,
        update_us=update_percentiles(update_seconds[window - 1 :]),
    )
    return EstimationRun(
        report=report,
        estimates=estimates,
        truth=truth,
        thrusts=thrusts,
        measurements=measurements,
        update_seconds=update_seconds,
        bias_error_late=float(bias_error[bias_error.size // 2 :].max()),
        failed_solves=estimator.failed_solves,
        rejected_readings=estimator.rejected_readings,
        force_rmse_stance_n=rmse(
            estimates.force[estimates.contact], truth.leg_force[estimates.contact]
        ),
        window=window,
    )


def replay(
    estimator: PogoXEstimator, thrusts: list[float | None], measurements: list[VerticalMeasurement]
) -> np.ndarray:
    """Feed a recorded run to a fresh estimator; the wall time of each update (s).

    The estimator is reset first; its history then holds the replayed estimates.
    """
    estimator.reset()
    seconds = np.empty(len(measurements))
    for index, (thrust, measurement) in enumerate(zip(thrusts, measurements, strict=True)):
        start = time.perf_counter()
        estimator.update(thrust, measurement)
        seconds[index] = time.perf_counter() - start
    return seconds
