"""The generic MuJoCo adapter against hand-derived cases (a mass on a spring)."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import scipy.integrate

from hybrid_deepc.plants import Plant, PlantError, SimulationDiverged
from hybrid_deepc.plants.mujoco import MeasurementNoise, MujocoBindings, MujocoPlant

MASS, STIFFNESS, GRAVITY = 2.0, 500.0, 9.81
REST_HEIGHT = 1.0  # body height at qpos = 0, where the spring is relaxed


def spring_xml(stiffness: float = STIFFNESS, timestep: float = 0.0005) -> str:
    """A body of mass MASS on a vertical slide joint with a spring to its rest height."""
    return f"""
<mujoco>
  <option timestep="{timestep}" integrator="Euler" gravity="0 0 {-GRAVITY}"/>
  <worldbody>
    <body name="mass" pos="0 0 {REST_HEIGHT}">
      <joint name="z" type="slide" axis="0 0 1" stiffness="{stiffness}"/>
      <inertial pos="0 0 0" mass="{MASS}" diaginertia="0.1 0.1 0.1"/>
      <site name="imu"/>
    </body>
  </worldbody>
  <actuator><motor name="push" joint="z"/></actuator>
  <sensor><accelerometer name="acc" site="imu"/></sensor>
</mujoco>"""


BINDINGS = MujocoBindings(body="mass", body_joint="z", thrust_actuator="push", accelerometer="acc")
EQUILIBRIUM = REST_HEIGHT - MASS * GRAVITY / STIFFNESS
OMEGA = np.sqrt(STIFFNESS / MASS)


def simulate(plant: MujocoPlant, steps: int, u: float = 0.0) -> np.ndarray:
    """Times, true heights and velocities after each of ``steps`` periods, shape (steps, 3)."""
    rows = []
    for _ in range(steps):
        plant.step(u)
        truth = plant.ground_truth()
        rows.append((truth.time, truth.z, truth.zdot))
    return np.array(rows)


def upward_crossings(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Linearly interpolated times where ``x`` crosses zero upwards."""
    k = np.flatnonzero((x[:-1] < 0) & (x[1:] >= 0))
    return t[k] - x[k] * (t[k + 1] - t[k]) / (x[k + 1] - x[k])


def test_mass_on_spring_period_and_amplitude() -> None:
    amplitude = 0.05
    with MujocoPlant(spring_xml(), BINDINGS, dt=0.005) as plant:
        assert isinstance(plant, Plant)
        assert plant.substeps == 10
        first = plant.reset({"z": EQUILIBRIUM + amplitude})
        assert first["z"] == pytest.approx(EQUILIBRIUM + amplitude, abs=1e-12)
        # at the top of the swing the specific force is g - omega^2 A (hand-derived)
        assert first["accel_z"] == pytest.approx(GRAVITY - OMEGA**2 * amplitude, rel=1e-6)
        log = simulate(plant, 1000)
    t, x, v = log[:, 0], log[:, 1] - EQUILIBRIUM, log[:, 2]
    period = np.diff(upward_crossings(t, x)).mean()
    assert period == pytest.approx(2 * np.pi / OMEGA, rel=2e-3)
    last_period = t > t[-1] - period
    assert np.abs(x[last_period]).max() == pytest.approx(amplitude, rel=1e-2)
    np.testing.assert_allclose(
        v, -amplitude * OMEGA * np.sin(OMEGA * t), atol=0.02 * amplitude * OMEGA
    )


def test_constant_thrust_shifts_the_equilibrium() -> None:
    thrust = 10.0
    with MujocoPlant(spring_xml(), BINDINGS, dt=0.005) as plant:
        plant.reset({"z": EQUILIBRIUM})
        x = simulate(plant, 400, u=thrust)[:, 1] - EQUILIBRIUM
    # released at the old equilibrium, it swings between 0 and 2 u / k about u / k
    assert x.max() == pytest.approx(2 * thrust / STIFFNESS, rel=1e-2)
    assert x.min() == pytest.approx(0.0, abs=1e-4)


def test_measurement_noise_is_seeded_and_has_the_given_spread() -> None:
    noise = MeasurementNoise(position=0.01, velocity=0.0, acceleration=0.5)

    def run(seed: int) -> np.ndarray:
        with MujocoPlant(spring_xml(), BINDINGS, dt=0.005, noise=noise) as plant:
            plant.reset({"z": EQUILIBRIUM}, seed=seed)
            rows = []
            for _ in range(1000):
                plant.step(0.0)
                m, truth = plant.observe(), plant.ground_truth()
                rows.append((m["z"] - truth.z, m["zdot"] - truth.zdot, m["accel_z"] - GRAVITY))
            return np.array(rows)

    errors = run(seed=3)
    np.testing.assert_array_equal(errors, run(seed=3))
    assert not np.array_equal(errors, run(seed=4))
    assert errors[:, 0].std() == pytest.approx(0.01, rel=0.1)
    assert np.all(errors[:, 1] == 0.0)
    assert errors[:, 2].std() == pytest.approx(0.5, rel=0.1)


def test_accelerometer_bias_walk_and_dropouts_are_seeded() -> None:
    dt, steps, walk, dropout = 0.005, 2000, 0.05, 0.1
    noise = MeasurementNoise(accel_bias=0.3, accel_bias_walk=walk, dropout=dropout)

    def run(seed: int, sensors: MeasurementNoise) -> tuple[np.ndarray, np.ndarray]:
        with MujocoPlant(spring_xml(), BINDINGS, dt=dt, noise=sensors) as plant:
            plant.reset({"z": EQUILIBRIUM + 0.02}, seed=seed)
            readings, biases = [], []
            for k in range(steps):
                plant.step(5.0 * np.sin(0.01 * k))
                m = plant.observe()
                readings.append((m["z"], m["zdot"], m["accel_z"]))
                biases.append(plant.ground_truth().accel_bias)
            return np.array(readings), np.array(biases)

    ideal, no_bias = run(seed=5, sensors=MeasurementNoise())
    readings, bias = run(seed=5, sensors=noise)
    again, _ = run(seed=5, sensors=noise)
    other, _ = run(seed=6, sensors=noise)
    np.testing.assert_array_equal(readings, again)  # NaN in the same places
    assert not np.array_equal(np.isnan(readings), np.isnan(other))
    assert np.all(no_bias == 0.0)
    lost = np.isnan(readings)
    assert lost.mean() == pytest.approx(dropout, abs=0.015)
    kept = ~lost
    # what is not lost is the ideal reading, plus the ground-truth bias on the accelerometer
    np.testing.assert_array_equal(readings[:, :2][kept[:, :2]], ideal[:, :2][kept[:, :2]])
    np.testing.assert_allclose(
        readings[kept[:, 2], 2] - ideal[kept[:, 2], 2], bias[kept[:, 2]], atol=1e-9
    )
    steps_of_walk = np.diff(np.concatenate([[0.3], bias]))
    assert steps_of_walk.std() == pytest.approx(walk * np.sqrt(dt), rel=0.1)
    assert abs(steps_of_walk.mean()) < 3 * walk * np.sqrt(dt) / np.sqrt(steps)


@pytest.mark.parametrize(
    ("field", "value"), [("dropout", 1.0), ("accel_bias_walk", -1.0), ("accel_bias", np.nan)]
)
def test_bad_noise_settings_are_rejected(field: str, value: float) -> None:
    with pytest.raises(PlantError, match=f"noise {field}"):
        MeasurementNoise(**{field: value})


def test_unstable_simulation_raises_instead_of_returning_garbage(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo logs its warning to MUJOCO_LOG.TXT in the cwd
    # omega * timestep = 2.2e2 >> 2: the explicit spring update explodes
    plant = MujocoPlant(spring_xml(stiffness=1e9, timestep=0.01), BINDINGS, dt=0.01)
    plant.reset({"z": EQUILIBRIUM + 0.01})
    with pytest.raises(SimulationDiverged, match="diverged at t = "):
        for _ in range(100):
            plant.step(0.0)
    with pytest.raises(PlantError, match="call reset"):
        plant.step(0.0)
    assert np.isfinite(plant.reset({"z": EQUILIBRIUM})["z"])


@pytest.mark.parametrize("bad", [np.nan, np.inf])
def test_non_finite_command_is_rejected(bad: float) -> None:
    with MujocoPlant(spring_xml(), BINDINGS, dt=0.005) as plant, pytest.raises(PlantError):
        plant.step(bad)


def test_configuration_errors_name_the_problem() -> None:
    with pytest.raises(PlantError, match="not an integer multiple"):
        MujocoPlant(spring_xml(), BINDINGS, dt=0.0052)
    missing = MujocoBindings(body="mass", body_joint="z", thrust_actuator="x", accelerometer="acc")
    with pytest.raises(PlantError, match="thrust actuator 'x'"):
        MujocoPlant(spring_xml(), missing, dt=0.005)
    with pytest.raises(PlantError, match="does not compile"):
        MujocoPlant("<mujoco><worldbody><body/></mujoco>", BINDINGS, dt=0.005)


def test_closed_plant_refuses_to_step() -> None:
    with MujocoPlant(spring_xml(), BINDINGS, dt=0.005) as plant:
        plant.step(0.0)
    plant.close()
    with pytest.raises(PlantError, match="closed"):
        plant.step(0.0)


def ranged_xml(look: str) -> str:
    """The spring mass above a floor at z = 0, with a rangefinder looking ``look`` (x y z)."""
    return (
        spring_xml()
        .replace("<worldbody>", '<worldbody><geom name="floor" type="plane" size="1 1 0.1"/>')
        .replace('<site name="imu"/>', f'<site name="imu"/><site name="range" zaxis="{look}"/>')
        .replace("</sensor>", '<rangefinder name="range" site="range"/></sensor>')
    )


def test_range_sensor_reads_the_distance_along_its_site_axis() -> None:
    bindings = dataclasses.replace(BINDINGS, range_sensor="range")
    with MujocoPlant(ranged_xml("0 0 -1"), bindings, dt=0.005) as plant:
        assert plant.reset({"z": EQUILIBRIUM})["range_m"] == pytest.approx(EQUILIBRIUM, abs=1e-12)
        for _ in range(20):
            plant.step(0.0)
            assert plant.observe()["range_m"] == pytest.approx(plant.ground_truth().z, abs=1e-12)
    with MujocoPlant(ranged_xml("0 0 1"), bindings, dt=0.005) as plant:
        assert np.isnan(plant.observe()["range_m"])  # nothing above: MuJoCo reports -1
    with MujocoPlant(ranged_xml("0 0 -1"), BINDINGS, dt=0.005) as plant:
        assert "range_m" not in plant.observe().channels  # not bound
    with pytest.raises(PlantError, match="'acc' is not a rangefinder"):
        MujocoPlant(spring_xml(), dataclasses.replace(BINDINGS, range_sensor="acc"), dt=0.005)


def free_slide_xml(gravity: float = 0.0) -> str:
    """A body of mass MASS on a vertical slide joint without a spring."""
    xml = spring_xml(stiffness=0.0)
    return xml.replace(f'gravity="0 0 {-GRAVITY}"', f'gravity="0 0 {-gravity}"')


def test_a_linear_passive_law_matches_the_native_joint_spring() -> None:
    with MujocoPlant(spring_xml(), BINDINGS, dt=0.005) as native:
        native.reset({"z": EQUILIBRIUM + 0.05})
        expected = simulate(native, 300)
    laws = {"z": lambda q, qdot: -STIFFNESS * q}
    with MujocoPlant(spring_xml(stiffness=0.0), BINDINGS, dt=0.005, passive_forces=laws) as plant:
        plant.reset({"z": EQUILIBRIUM + 0.05})
        np.testing.assert_allclose(simulate(plant, 300), expected, rtol=0, atol=1e-9)


@pytest.mark.parametrize("hardening", [0.0, 2e5, 1e6])
def test_a_cubic_passive_law_oscillates_with_the_duffing_period(hardening: float) -> None:
    # m q'' = -k q - k3 q^3 released at rest from q = A:
    # T = 4 int_0^A dq / sqrt(2 (V(A) - V(q)) / m); with q = A sin(theta) the integrand is smooth
    amplitude = 0.04

    def integrand(theta: float) -> float:
        energy = 0.5 * STIFFNESS + 0.25 * hardening * amplitude**2 * (1 + np.sin(theta) ** 2)
        return 1.0 / np.sqrt(2.0 / MASS * energy)

    period = 4 * scipy.integrate.quad(integrand, 0.0, np.pi / 2)[0]
    laws = {"z": lambda q, qdot: -STIFFNESS * q - hardening * q**3}
    with MujocoPlant(free_slide_xml(), BINDINGS, dt=0.005, passive_forces=laws) as plant:
        plant.reset({"z": REST_HEIGHT + amplitude})
        log = simulate(plant, 1000)
    t, x = log[:, 0], log[:, 1] - REST_HEIGHT
    assert np.diff(upward_crossings(t, x)).mean() == pytest.approx(period, rel=2e-3)
    assert np.abs(x).max() == pytest.approx(amplitude, rel=1e-2)


def test_passive_laws_name_their_joint_and_a_non_finite_force_diverges() -> None:
    with pytest.raises(PlantError, match="passive-force joint 'nope'"):
        MujocoPlant(spring_xml(), BINDINGS, dt=0.005, passive_forces={"nope": lambda q, v: 0.0})
    laws = {"z": lambda q, qdot: np.inf if q < -0.01 else 0.0}
    with MujocoPlant(free_slide_xml(GRAVITY), BINDINGS, dt=0.005, passive_forces=laws) as plant:
        plant.reset()
        with pytest.raises(SimulationDiverged, match="passive force of joint 'z'"):
            simulate(plant, 100)
        with pytest.raises(PlantError, match="diverged"):
            plant.step(0.0)


def test_a_plant_continues_another_ones_run_with_a_stiffer_spring() -> None:
    noise = MeasurementNoise(position=1e-3, accel_bias_walk=0.1, dropout=0.1)
    soft = MujocoPlant(spring_xml(), BINDINGS, dt=0.005, noise=noise)
    soft.reset({"z": EQUILIBRIUM + 0.05}, seed=4)
    simulate(soft, 37)
    reference = MujocoPlant(spring_xml(), BINDINGS, dt=0.005, noise=noise)
    reference.reset({"z": EQUILIBRIUM + 0.05}, seed=4)
    simulate(reference, 37)
    same = MujocoPlant(spring_xml(), BINDINGS, dt=0.005, noise=noise)
    same.continue_from(soft, ["z"])
    assert same.observe() == soft.observe() and same.ground_truth() == soft.ground_truth()
    # the same model continued is the uninterrupted run, noise and dropouts included
    np.testing.assert_array_equal(simulate(same, 50), simulate(reference, 50))
    stiff = MujocoPlant(spring_xml(4 * STIFFNESS), BINDINGS, dt=0.005)
    stiff.continue_from(reference, ["z"])
    x0, v0 = reference.ground_truth().z, reference.ground_truth().zdot
    t0 = reference.time
    log = simulate(stiff, 200)
    # from the carried-over state, the stiffer spring's own oscillation (hand-derived)
    omega = 2 * OMEGA
    equilibrium = REST_HEIGHT - MASS * GRAVITY / (4 * STIFFNESS)
    t = log[:, 0] - t0
    expected = equilibrium + (x0 - equilibrium) * np.cos(omega * t) + v0 / omega * np.sin(omega * t)
    np.testing.assert_allclose(log[:, 1], expected, atol=2e-3 * abs(x0 - equilibrium) + 1e-4)
    with pytest.raises(PlantError, match="carried-over joint 'q'"):
        stiff.continue_from(reference, ["q"])
