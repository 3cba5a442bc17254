"""The terrain of a run changing at an apex, and the per-cycle scores of the closed loop."""

from __future__ import annotations

import itertools
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from hybrid_deepc.cli import main
from problems.pogox.control.loop import RunResult, run_closed_loop
from problems.pogox.control.pd import PDGains, PDHeightController, PDTracker
from problems.pogox.control.reference import SampledHop, recorded_hop
from problems.pogox.data.dataset import load_dataset
from problems.pogox.estimation.model import SENSOR_NOISE
from problems.pogox.estimation.simple import OracleEstimator
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrain_change import TerrainChange, TerrainSwitchingPlant
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import PogoXError, VerticalMeasurement

pytestmark = pytest.mark.integration

ROBOT, SIM = RobotParams(), SimulationParams()
MATTRESS, AIR = make_terrain("mattress"), make_terrain("air-mattress")


def drop(plant: Any, steps: int, switch_at: int | None = None) -> np.ndarray:
    """Readings of ``steps`` steps of a drop from 1.3 m at a constant thrust (noisy sensors)."""
    rows = []
    plant.reset({"z": 1.3}, seed=3)
    for k in range(steps):
        if k == switch_at:
            plant.switch_terrain(AIR)
        m, t = VerticalMeasurement.of(plant.observe()), plant.ground_truth()
        rows.append((m.z, m.zdot, m.accel_z, m.contact, t.leg_force, t.terrain_deflection))
        plant.step(5.0)
    return np.array(rows, dtype=float)


def test_a_switch_at_the_start_is_a_run_on_the_new_terrain_bit_for_bit() -> None:
    switched = drop(TerrainSwitchingPlant(ROBOT, MATTRESS, SIM, SENSOR_NOISE), 300, switch_at=0)
    fresh = drop(make_plant(ROBOT, AIR, SIM, SENSOR_NOISE), 300)
    np.testing.assert_array_equal(switched, fresh)


def test_before_the_switch_the_plant_is_the_first_terrains_and_after_it_the_new_ones() -> None:
    switch = 60  # in flight: the first touchdown comes about 50 steps later
    switched = drop(TerrainSwitchingPlant(ROBOT, MATTRESS, SIM, SENSOR_NOISE), 300, switch)
    mattress = drop(make_plant(ROBOT, MATTRESS, SIM, SENSOR_NOISE), 300)
    air = drop(make_plant(ROBOT, AIR, SIM, SENSOR_NOISE), 300)
    contact = np.flatnonzero(air[:, 3])
    assert contact.size and contact[0] > switch
    np.testing.assert_array_equal(switched[:switch], mattress[:switch])
    # the flight before is the same on every terrain, to rounding (the models' solvers
    # differ), and the contact after is the air mattress's, not the mattress's
    np.testing.assert_allclose(switched[switch:], air[switch:], rtol=0, atol=1e-9)
    assert np.max(np.abs(mattress[contact, 5] - air[contact, 5])) > 5e-3


def test_the_terrain_changes_only_in_flight_and_back_at_reset() -> None:
    plant = TerrainSwitchingPlant(ROBOT, MATTRESS, SIM)
    plant.reset({"z": ROBOT.z_nominal - 0.01})
    for _ in range(20):
        plant.step(0.0)
    assert VerticalMeasurement.of(plant.observe()).contact
    with pytest.raises(PogoXError, match="only in flight"):
        plant.switch_terrain(AIR)
    plant.reset({"z": 1.3})
    plant.switch_terrain(AIR)
    assert plant.terrain == AIR and plant.switched_at == 0.0
    plant.reset({"z": 1.3})
    assert plant.terrain == MATTRESS and plant.switched_at is None
    with pytest.raises(PogoXError, match="cycle >= 1"):
        TerrainChange(0, AIR)


@pytest.fixture(scope="module")
def reference(mattress_folder: Path) -> SampledHop:
    return recorded_hop(load_dataset(mattress_folder), 1.3)


def pd_run(
    reference: SampledHop, path: Path, cycles: int, change: TerrainChange | None
) -> RunResult:
    """A PD closed loop on the mattress (oracle estimator), the terrain changing as ``change``."""
    pd = PDHeightController(
        PDGains(), ROBOT.mass, SIM.gravity, (ROBOT.thrust_min, ROBOT.thrust_max(SIM.gravity))
    )
    with TerrainSwitchingPlant(ROBOT, MATTRESS, SIM) as plant:
        hooks = (change.hook(plant),) if change else ()
        return run_closed_loop(
            PDTracker(pd, reference),
            plant,
            OracleEstimator(plant),
            reference,
            ROBOT,
            cycles,
            path,
            progress=False,
            apex_hooks=hooks,
        )


def test_a_run_equals_the_unswitched_run_until_the_apex_of_its_change(
    reference: SampledHop, tmp_path: Path
) -> None:
    plain = pd_run(reference, tmp_path / "plain.csv", 4, None)
    changed = pd_run(reference, tmp_path / "changed.csv", 4, TerrainChange(2, AIR))
    a, b = plain.samples, changed.samples
    apexes = cycle_starts(a)
    assert len(apexes) >= 3 and not changed.metrics["fell"]
    switch = apexes[1]  # the apex that starts cycle 2
    for name in ("z", "zdot", "thrust", "force_true", "force_estimate"):
        np.testing.assert_array_equal(a[name][:switch], b[name][:switch])
    after = slice(switch, None)
    stance = b["contact"][after] == 1
    assert np.max(np.abs(a["force_true"][after] - b["force_true"][after])[stance]) > 1.0


def cycle_starts(log: dict[str, np.ndarray]) -> list[int]:
    """Rows where a cycle starts: the first row past an apex (true velocity turning down in
    flight), the loop's rule on the oracle's exact velocity."""
    zdot, flight = log["zdot"], log["contact"] == 0
    turn = (zdot[1:] <= 0) & (zdot[:-1] > 0) & flight[1:] & flight[:-1]
    return list(np.flatnonzero(turn) + 1)


def test_height_rmse_by_cycle_is_the_rms_of_each_hop_apex_to_apex(
    reference: SampledHop, tmp_path: Path
) -> None:
    cycles = 4
    result = pd_run(reference, tmp_path / "log.csv", cycles, None)
    metrics, log = result.metrics, result.samples
    by_cycle, steps = metrics["height_rmse_by_cycle_m"], metrics["steps_by_cycle"]
    assert len(by_cycle) == len(steps) == cycles
    bounds = [0, *cycle_starts(log)[: cycles - 1], log["z"].size]
    error = log["z"] - log["z_ref"]
    expected = [np.sqrt(np.mean(error[lo:hi] ** 2)) for lo, hi in itertools.pairwise(bounds)]
    np.testing.assert_allclose(by_cycle, expected, rtol=1e-12)
    assert steps == [hi - lo for lo, hi in itertools.pairwise(bounds)]
    whole = np.sqrt(np.dot(steps, np.square(by_cycle)) / sum(steps))
    assert whole == pytest.approx(metrics["height_rmse_m"], rel=1e-12)


def test_run_command_changes_the_terrain_and_scores_each_cycle(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arguments = ["pogox", "run", "--controller", "pd", "--reference", "recorded", "--json"]
    arguments += ["--data", str(mattress_folder), "--out", str(tmp_path), "--cycles", "3"]
    change = ["--terrain-change-at", "2", "--terrain-to", "air-mattress"]
    assert main([*arguments, *change, "--terrain-to-param", "gauge_pressure=2000"]) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert len(report["height_rmse_by_cycle_m"]) == 3
    assert report["terrain_change"]["cycle"] == 2
    assert report["terrain_change"]["to"]["name"] == "air-mattress"
    assert report["terrain_change"]["to"]["gauge_pressure"] == 2000.0
    assert report["terrain_change"]["at_s"] > 0 and not report["fell"]
    assert main([*arguments, "--terrain-change-at", "2"]) == 2
    assert "go together" in capsys.readouterr().err
    assert main([*arguments, *change, "--plant", "px4-loopback"]) == 2
    assert "mujoco only" in capsys.readouterr().err
