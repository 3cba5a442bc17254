"""PogoX model: force sign conventions and static balances derived by hand."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from hybrid_deepc.plants.px4 import RangeContactModel
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.response import ringing, terrain_response
from problems.pogox.robot.terrains import AirMattressTerrain, MattressTerrain, make_terrain
from problems.pogox.types import PogoXError, VerticalMeasurement

ROBOT, SIM = RobotParams(), SimulationParams()
WEIGHT = ROBOT.mass * SIM.gravity
BODY_WEIGHT = ROBOT.body_mass * SIM.gravity


def standing_average(terrain: str, settle: int = 1000, periods: int = 4) -> dict[str, float]:
    """Mean readings over whole periods of the residual leg bounce, robot standing, no thrust.

    The robot starts with its foot on the undeformed terrain and the leg uncompressed.
    """
    period = round(2 * np.pi * np.sqrt(ROBOT.body_mass / ROBOT.leg_stiffness) / SIM.dt)
    rows = []
    with make_plant(ROBOT, make_terrain(terrain), SIM) as plant:
        plant.reset({"z": ROBOT.z_nominal})
        for step in range(settle + periods * period):
            plant.step(0.0)
            measured, truth = VerticalMeasurement.of(plant.observe()), plant.ground_truth()
            if step >= settle:
                assert measured.contact
                rows.append(
                    (
                        truth.contact_force,
                        truth.leg_force,
                        measured.leg_compression,
                        measured.accel_z,
                        truth.terrain_deflection,
                    )
                )
    keys = ("contact_force", "leg_force", "leg_compression", "accel_z", "terrain_deflection")
    return dict(zip(keys, np.mean(rows, axis=0), strict=True))


def test_standing_on_rigid_ground() -> None:
    # static equilibrium: the leg carries the body, the ground carries body and foot
    squat = BODY_WEIGHT / ROBOT.leg_stiffness
    mean = standing_average("rigid")
    assert mean["contact_force"] == pytest.approx(WEIGHT, rel=5e-3)
    assert mean["leg_force"] == pytest.approx(BODY_WEIGHT, rel=5e-3)
    assert mean["leg_compression"] == pytest.approx(squat, rel=5e-3)
    assert mean["accel_z"] == pytest.approx(SIM.gravity, rel=5e-3)
    assert mean["terrain_deflection"] == 0.0


def test_mattress_carries_the_weight_on_its_parallel_spring_only() -> None:
    # once the Maxwell branch has relaxed, the standard linear solid is the spring k1 alone
    sink = WEIGHT / MattressTerrain().stiffness
    mean = standing_average("mattress")
    assert mean["terrain_deflection"] == pytest.approx(sink, rel=5e-3)
    assert mean["contact_force"] == pytest.approx(WEIGHT, rel=5e-3)


@pytest.mark.parametrize("node_follows", [False, True])
def test_mattress_plate_obeys_the_standard_linear_solid(node_follows: bool) -> None:
    # plate released 1 cm down, robot hovering clear of it. With s the plate position and
    # f the Maxwell force on it: m s'' = -k1 s - c1 s' - f,  f' = k2 s' - f k2 / c2.
    # The same (s, s') with a different Maxwell state f(0) (the hidden memory) moves differently.
    t = MattressTerrain()
    drop = 0.01
    f0 = 0.0 if node_follows else -t.maxwell_stiffness * drop
    a = np.array(
        [
            [0.0, 1.0, 0.0],
            [-t.stiffness / t.surface_mass, -t.damping / t.surface_mass, -1 / t.surface_mass],
            [0.0, t.maxwell_stiffness, -t.maxwell_stiffness / t.maxwell_damping],
        ]
    )
    with make_plant(ROBOT, t, SIM) as plant:
        plant.reset({"z": 2.0})
        qpos = plant.data.qpos
        qpos[plant.model.joint("mattress_z").qposadr[0]] = -drop
        if node_follows:
            qpos[plant.model.joint("mattress_maxwell").qposadr[0]] = -drop
        mujoco.mj_forward(plant.model, plant.data)
        plate = []
        for _ in range(60):
            plant.step(WEIGHT)  # hover
            plate.append(-plant.ground_truth().terrain_deflection)
    transition = scipy.linalg.expm(a * SIM.dt)
    state, expected = np.array([-drop, 0.0, f0]), []
    for _ in plate:
        state = transition @ state
        expected.append(state[0])
    np.testing.assert_allclose(plate, expected, atol=0.03 * drop)


def test_air_mattress_carries_the_weight_on_its_gas_spring() -> None:
    # standing, the plate sinks until the adiabatic gas spring carries the robot:
    # A p0 ((V0 / (V0 - A d))^gamma - 1) = m g, solved here with brentq
    t = AirMattressTerrain()

    def excess(d: float) -> float:
        ratio = t.volume / (t.volume - t.area * d)
        return t.area * t.absolute_pressure * (ratio**t.gamma - 1) - WEIGHT

    sink = scipy.optimize.brentq(excess, 0.0, 0.5 * t.tube_diameter)
    assert sink < WEIGHT / t.stiffness  # the spring stiffens with the deflection
    mean = standing_average("air-mattress", settle=4000)  # little damping: a long settle
    assert mean["terrain_deflection"] == pytest.approx(sink, rel=1e-3)
    assert mean["contact_force"] == pytest.approx(WEIGHT, rel=5e-3)


def test_air_mattress_rings_at_the_derived_frequency_after_the_foot_leaves() -> None:
    t = AirMattressTerrain()
    # the derivation of the module docstring: 1.4 * 104325 Pa * (0.015 m^2)^2 / 0.0149 m^3
    assert t.stiffness == pytest.approx(2.20e3, rel=5e-3)
    assert t.plate_mass == pytest.approx(0.0094, rel=5e-3)
    assert t.ringing_frequency == pytest.approx(76.8, abs=0.1)
    response = terrain_response(t)
    assert response.ringing_hz == pytest.approx(t.ringing_frequency, rel=0.02)
    # the surface motion's spectrum peaks there too (resolution 1 / window)
    x = response.deflection - response.deflection[-response.deflection.size // 4 :].mean()
    spectrum = np.abs(np.fft.rfft(x, n=16 * x.size))
    frequencies = np.fft.rfftfreq(16 * x.size, d=SIM.timestep)
    window = response.time[-1] - response.time[0]
    peak = frequencies[np.argmax(spectrum)]
    assert abs(peak - t.ringing_frequency) < 1 / window
    assert 0.5 * t.damping_ratio < response.damping_ratio < 2 * t.damping_ratio


@pytest.mark.parametrize("terrain", ["rigid", "mattress"])
def test_the_rigid_floor_and_the_foam_like_mattress_do_not_ring(terrain: str) -> None:
    response = terrain_response(make_terrain(terrain))
    assert response.ringing_hz is None and response.damping_ratio is None
    assert 0.0 < response.energy_loss < 1.0


def test_ringing_recovers_a_damped_sinusoid() -> None:
    frequency, zeta = 40.0, 0.05
    omega = 2 * np.pi * frequency / np.sqrt(1 - zeta**2)
    time = np.arange(0.0, 0.5, 1e-4)
    signal = 1e-3 * np.exp(-zeta * omega * time) * np.cos(omega * np.sqrt(1 - zeta**2) * time)
    measured, damping = ringing(time, signal + 0.2)
    assert measured == pytest.approx(frequency, rel=2e-3)
    assert damping == pytest.approx(zeta, rel=0.05)
    assert ringing(time, 1e-3 * np.exp(-time / 0.1)) == (None, None)


@pytest.mark.parametrize("terrain", ["rigid", "mattress", "air-mattress", "flex"])
def test_leg_force_obeys_newton_on_the_body_during_a_hop(terrain: str) -> None:
    # body: m_b (zddot + g) = thrust + F, and the accelerometer reads zddot + g
    thrust = 3.0
    with make_plant(ROBOT, make_terrain(terrain), SIM) as plant:
        plant.reset({"z": 0.8})
        contact, leg, accel, foot = [], [], [], []
        for _ in range(100):
            plant.step(thrust)
            measured, truth = VerticalMeasurement.of(plant.observe()), plant.ground_truth()
            contact.append(measured.contact)
            leg.append(truth.leg_force)
            accel.append(measured.accel_z)
            foot.append(truth.contact_force)
    leg, accel, foot = np.array(leg), np.array(accel), np.array(foot)
    np.testing.assert_allclose(leg, ROBOT.body_mass * accel - thrust, atol=1e-6)
    in_contact = np.array(contact)
    assert in_contact.any() and not in_contact.all()
    assert leg[in_contact].max() > 2 * WEIGHT  # the landing pushes the body up
    assert np.all(foot >= 0) and np.all(foot[~in_contact] == 0.0)


def test_terrain_parameters_are_configurable_and_checked() -> None:
    assert make_terrain("mattress", {"stiffness": "900"}).stiffness == 900.0
    assert make_terrain("flex", {"cells": "2"}).cells == 2
    with pytest.raises(PogoXError, match="no parameter 'stifness'"):
        make_terrain("mattress", {"stifness": "900"})
    with pytest.raises(PogoXError, match="unknown terrain"):
        make_terrain("trampoline")
    with pytest.raises(PogoXError, match="not a valid float"):
        make_terrain("mattress", {"stiffness": "soft"})


@pytest.mark.parametrize("terrain", ["rigid", "mattress"])
def test_range_sensor_sees_the_surface_beside_the_foot_and_gives_the_contact(
    terrain: str,
) -> None:
    # range = body height + sensor height - surface height, the surface being pushed down
    # by the terrain deflection; the contact from a centimetre reading is the touch contact
    contact_model = RangeContactModel(ROBOT.touchdown_range, contact_threshold_m=0.0)
    with make_plant(ROBOT, make_terrain(terrain), SIM) as plant:
        plant.reset({"z": 0.8})
        touch, ranged = [], []
        for _ in range(150):
            plant.step(3.0)
            measured, truth = VerticalMeasurement.of(plant.observe()), plant.ground_truth()
            assert measured.range_m is not None
            surface = -truth.terrain_deflection
            assert measured.range_m == pytest.approx(
                truth.z + ROBOT.range_sensor_z - surface, abs=1e-9
            )
            touch.append(measured.contact)
            ranged.append(contact_model.leg(round(measured.range_m, 2))[0])
    assert sum(np.diff(touch) != 0) == 2  # one touchdown, one liftoff
    assert ranged == touch


def test_flex_is_invisible_to_the_range_sensor() -> None:
    with make_plant(ROBOT, make_terrain("flex"), SIM) as plant:
        assert VerticalMeasurement.of(plant.reset({"z": 0.8})).range_m is None
