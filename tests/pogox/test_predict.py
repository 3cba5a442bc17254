"""The prediction check: spring-damper baseline and the data transition matrix on PogoX data."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from hybrid_deepc.cli import main
from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import DataError
from hybrid_deepc.predictors import DataTransitionMatrix
from problems.pogox.checks.predict import nrmse, prediction_check, rolling_forecast
from problems.pogox.data.collect import CollectionConfig, collect
from problems.pogox.ground.spring_damper import SpringDamperModel
from problems.pogox.robot.terrains import make_terrain
from tests.budget import examples

REPORT_KEYS = {
    "terrain",
    "t_ini",
    "horizon",
    "dac_nrmse",
    "spring_damper_nrmse",
    "samples_train",
    "samples_test",
}


@settings(max_examples=examples(30), deadline=None)
@given(
    stiffness=st.floats(10.0, 5e3),
    damping=st.floats(0.0, 50.0),
    offset=st.floats(-20.0, 20.0),
    contact_inputs=st.integers(4, 40).flatmap(
        lambda n: arrays(np.float64, (n, 2), elements=st.floats(-1.0, 1.0))
    ),
)
def test_spring_damper_fits_recover_a_static_law(
    stiffness: float, damping: float, offset: float, contact_inputs: np.ndarray
) -> None:
    design = np.column_stack([contact_inputs, np.ones(len(contact_inputs))])
    assume(np.all(np.any(contact_inputs != 0.0, axis=1)) and np.linalg.cond(design) < 1e3)
    u = np.zeros((2 * len(contact_inputs), 2))
    u[::2] = contact_inputs  # contact rows; the others are flight rows
    in_contact = np.any(u != 0.0, axis=1)
    y = np.where(in_contact, offset - stiffness * u[:, 0] - damping * u[:, 1], 0.0)
    model = SpringDamperModel.fit([Trajectory(u, y)])
    assert (model.stiffness, model.damping, model.offset) == pytest.approx(
        (stiffness, damping, offset), rel=1e-6, abs=1e-6
    )
    np.testing.assert_allclose(model.force(u[in_contact]), y[in_contact], atol=1e-6)
    # through zero: the normal equations of y = -[d, zdot] (k, c) on the contact rows
    through_zero = SpringDamperModel.fit([Trajectory(u, y)], "zero-offset")
    a = -u[in_contact]
    expected = np.linalg.solve(a.T @ a, a.T @ y[in_contact])
    assert through_zero.offset == 0.0
    assert (through_zero.stiffness, through_zero.damping) == pytest.approx(
        tuple(expected), rel=1e-6, abs=1e-6
    )


def test_spring_damper_fit_rejects_too_few_contacts_and_unknown_fits() -> None:
    u = np.zeros((10, 2))
    u[3] = (0.01, -0.5)
    u[5] = (0.02, -0.3)
    y = np.zeros(10)
    assert SpringDamperModel.fit([Trajectory(u, y)], "zero-offset").offset == 0.0
    with pytest.raises(DataError, match="at least 3 contact samples, got 2"):
        SpringDamperModel.fit([Trajectory(u, y)])
    with pytest.raises(DataError, match="unknown spring-damper fit 'free'"):
        SpringDamperModel.fit([Trajectory(u, y)], "free")


def test_rolling_forecast_windows_line_up_with_the_data() -> None:
    # a linear system the predictor represents exactly: y(k) = -300 u0(k) - 2 u1(k-1)
    rng = np.random.default_rng(2)
    u = rng.normal(size=(400, 2))
    y = -300 * u[:, 0] - 2 * np.r_[0.0, u[:-1, 1]]
    data = Trajectory(u, y)
    predictor = DataTransitionMatrix.fit(data, 4, 3, lambda_g=1.0, lambda_y=1e6)
    forecast = rolling_forecast(predictor, SpringDamperModel(300.0, 0.0), data, np.ones(400, bool))
    assert forecast.starts[0] == 4 and forecast.predicted.shape == (400 - 7 + 1, 3)
    np.testing.assert_array_equal(forecast.actual[:, 0], y[4 : 4 + forecast.starts.size])
    np.testing.assert_allclose(forecast.predicted, forecast.actual, atol=1e-6)
    assert nrmse(forecast.predicted, forecast.actual, forecast.contact, np.ptp(y)) < 1e-8


@pytest.mark.integration
def test_predict_command_short_run(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()
    command = ["pogox", "predict", "--data", str(mattress_folder), "--out", str(tmp_path)]
    status = main([*command, "--json"])
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(report) == REPORT_KEYS
    assert report["terrain"] == "mattress"
    assert (report["t_ini"], report["horizon"]) == (30, 10)
    assert report["dac_nrmse"] < 0.15
    assert report["dac_nrmse"] <= 0.5 * report["spring_damper_nrmse"]
    assert report["samples_train"] > 5 * report["samples_test"] > 0
    assert (tmp_path / "force_prediction.png").stat().st_size > 10_000
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["spring_damper"]["stiffness"] > 0


def test_predict_refuses_a_dataset_of_another_terrain(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    collect(make_terrain("rigid"), CollectionConfig(cycles=7), out=tmp_path, progress=False)
    status = main(["pogox", "predict", "--terrain", "flex", "--data", str(tmp_path)])
    assert status == 2
    assert "collected on 'rigid'" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("terrain", ["mattress", "flex"])
def test_full_collection_meets_the_prediction_goal(terrain: str) -> None:
    dataset = collect(make_terrain(terrain), CollectionConfig(), progress=False)
    assert dataset.meta["cycles_completed"] == 50
    apex_errors = [c["apex"] - c["target"] for c in dataset.meta["cycles"]]
    assert np.abs(apex_errors).max() < 0.02
    report = prediction_check(dataset).report
    assert report.dac_nrmse < 0.15
    assert report.dac_nrmse <= 0.5 * report.spring_damper_nrmse
