"""Plots of the checks: force forecasts against the data, estimates against ground truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from problems.pogox.checks.estimate import EstimationRun
from problems.pogox.checks.predict import PredictionResult
from problems.pogox.plotting import pyplot
from problems.pogox.types import PogoXError


def plot_forecast(path: Path, result: PredictionResult) -> None:
    """Save predicted against actual force along the test data (PNG).

    Top: the whole test data with every ``horizon``-th forecast. Bottom: the
    first stance with every forecast that starts in it.
    """
    plt = pyplot()
    report, forecast, test = result.report, result.forecast, result.test
    horizon = report.horizon
    if test.dt is None:
        raise PogoXError("the test data of a prediction check needs its sampling period dt")
    time = np.arange(len(test)) * test.dt
    force = test.y[:, 0]
    spring = result.model.force(test.u)
    contact = np.flatnonzero(result.contact)
    gaps = np.flatnonzero(np.diff(contact) > 1)
    first_stance = slice(contact[0] - 5, (contact[gaps[0]] if gaps.size else contact[-1]) + 5)
    figure, axes = plt.subplots(2, 1, figsize=(10, 7))
    for axis, window, every in ((axes[0], slice(None), horizon), (axes[1], first_stance, 1)):
        span = np.arange(len(test))[window]
        axis.plot(time[span], force[span], color="tab:blue", lw=1.8, label="actual F")
        axis.plot(time[span], spring[span], "--", color="tab:green", lw=1, label="spring-damper")
        starts = forecast.starts
        shown = np.flatnonzero((starts >= span[0]) & (starts + horizon <= span[-1] + 1))[::every]
        for count, w in enumerate(shown):
            label = "data-augmented (DTM) forecasts" if count == 0 else None
            steps = starts[w] + np.arange(horizon)
            axis.plot(time[steps], forecast.predicted[w], color="tab:red", lw=0.8, label=label)
        axis.set_ylabel("F (N)")
        axis.legend(loc="upper right", fontsize=8)
    axes[0].set_title(
        f"{report.terrain}: {horizon}-step forecasts (t_ini {report.t_ini}) on held-out data; "
        f"NRMSE DTM {report.dac_nrmse:.3f}, spring-damper {report.spring_damper_nrmse:.3f}"
    )
    axes[1].set_title("first stance of the test data, every forecast")
    axes[1].set_xlabel("time in the test data (s)")
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def plot_estimates(path: Path, run: EstimationRun) -> None:
    """Save estimated against true force, height, velocity and bias (PNG).

    Left: the whole run, stance shaded. Right: the second stance, from 50 ms
    before touchdown to 150 ms after liftoff.
    """
    plt = pyplot()
    est, truth, report = run.estimates, run.truth, run.report
    t = truth.time
    measured_z = np.array([m.z for m in run.measurements])
    edges = np.flatnonzero(np.diff(est.contact.astype(int)))
    starts, ends = edges[::2] + 1, edges[1::2] + 1
    hop = 1 if ends.size > 1 else 0
    zoom = (t >= t[starts[hop]] - 0.05) & (t <= t[ends[hop]] + 0.15) if ends.size else t >= 0
    panels = (
        ("leg force (N)", truth.leg_force, est.force, None),
        ("height (m)", truth.z, est.z, measured_z),
        ("velocity (m/s)", truth.zdot, est.zdot, None),
        ("accelerometer bias (m/s^2)", truth.accel_bias, est.bias, None),
    )
    figure, axes = plt.subplots(
        len(panels), 2, figsize=(14, 10), sharex="col", gridspec_kw={"width_ratios": (3, 1)}
    )
    for row, (label, true, estimate, measured) in zip(axes, panels, strict=True):
        for axis, shown in zip(row, (slice(None), zoom), strict=True):
            if measured is not None:
                axis.plot(t[shown], measured[shown], ".", color="0.5", ms=2, label="measured")
            axis.plot(t[shown], true[shown], color="tab:blue", lw=1.6, label="true")
            axis.plot(t[shown], estimate[shown], "--", color="tab:red", lw=1.0, label="MHE")
            axis.fill_between(
                t[shown],
                0,
                1,
                where=est.contact[shown],
                color="0.88",
                transform=axis.get_xaxis_transform(),
            )
        row[0].set_ylabel(label)
        row[0].legend(loc="upper right", fontsize=8)
    axes[0, 0].set_title(
        f"{report.terrain}: force RMSE {report.force_rmse_n:.2f} N (peak "
        f"{report.force_peak_n:.1f} N), height RMSE {1e3 * report.height_rmse_m:.2f} mm, "
        f"velocity RMSE {100 * report.velocity_rmse_mps:.2f} cm/s; stance shaded"
    )
    axes[0, 1].set_title("one stance")
    axes[-1, 0].set_xlabel("time (s)")
    axes[-1, 1].set_xlabel("time (s)")
    figure.tight_layout()
    figure.savefig(path, dpi=110)
    plt.close(figure)
