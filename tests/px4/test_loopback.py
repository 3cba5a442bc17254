"""The PX4 adapter against the loopback autopilot: real MAVLink 2 over UDP on 127.0.0.1.

The physics core is :class:`VerticalPointMass` (1 kg on the z axis over a rigid
ground), except in the last test, which flies the PogoX MuJoCo plant. Every
test binds free loopback ports, bounds every wait and joins every thread it
started (checked after each test).
"""

from __future__ import annotations

import random
import socket
import threading
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from hybrid_deepc.plants import LinkLost, Measurement, Plant, PlantError
from hybrid_deepc.plants.point_mass import VerticalPointMass
from hybrid_deepc.plants.px4 import (
    CommandRejected,
    LoopbackAutopilot,
    LoopbackConfig,
    MainMode,
    MessageTimeout,
    Px4Config,
    Px4Plant,
    ThrustModel,
    loopback_plant,
)
from hybrid_deepc.plants.px4.link import mavlink2
from hybrid_deepc.plants.px4.modes import AUTO_LAND, OFFBOARD
from problems.pogox.robot.mjcf import make_plant
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.terrains import RigidTerrain
from tests.px4.faults import SILENCE

pytestmark = pytest.mark.integration

MASS, GRAVITY = 1.0, 9.81
THRUST = ThrustModel(max_thrust_n=2.5 * MASS * GRAVITY)
#: Auto-disarm 0.2 s after landing instead of PX4's 2 s, to keep tests quick.
QUICK_STREAM_RULE = {"disarm_after_landing_s": 0.2}
QUICK_PRESTREAM = {"offboard_prestream_s": 0.4}

Factory = Callable[..., LoopbackAutopilot]


@pytest.fixture(autouse=True)
def no_leftover_threads() -> Iterator[None]:
    yield
    left = [t.name for t in threading.enumerate() if t.name.startswith("px4-")]
    assert not left, f"threads still running: {left}"


@pytest.fixture
def autopilot() -> Iterator[Factory]:
    """Start loopback autopilots (point-mass core); stop them all at teardown."""
    started: list[LoopbackAutopilot] = []

    def start(**overrides: object) -> LoopbackAutopilot:
        config = LoopbackConfig(thrust_model=THRUST, **overrides)
        pilot = LoopbackAutopilot(VerticalPointMass(MASS, dt=0.005, gravity=GRAVITY), config)
        started.append(pilot.start())
        return pilot

    yield start
    for pilot in started:
        pilot.stop()
    assert all(pilot.error is None for pilot in started)


def adapter_config(connection: str, **overrides: object) -> Px4Config:
    settings: dict[str, object] = {
        "thrust_model": THRUST,
        "dt": 0.01,
        "connect_timeout_s": 3.0,
        "command_timeout_s": 0.3,
        "command_retries": 2,
    }
    settings.update(overrides)
    return Px4Config(connection=connection, **settings)


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def pd_height(m: Measurement, target: float) -> float:
    """PD height controller with gravity compensation (N); natural frequency 4 rad/s, zeta 1."""
    return MASS * (GRAVITY + 16.0 * (target - m["z"]) - 8.0 * m["zdot"])


def fly(px4: Px4Plant, seconds: float, target: float = 1.0) -> list[Measurement]:
    m, log = px4.observe(), []
    for _ in range(round(seconds / px4.dt)):
        px4.step(pd_height(m, target))
        m = px4.observe()
        log.append(m)
    return log


def test_handshake_arms_and_enters_offboard(autopilot: Factory) -> None:
    pilot = autopilot()  # PX4's rule: > 2 Hz for at least 1 s
    with Px4Plant(adapter_config(f"udpout:127.0.0.1:{pilot.port}")) as px4:
        assert px4.mode is not None and px4.mode.main != MainMode.OFFBOARD
        m = px4.reset()
        assert (px4.mode, px4.armed) == (OFFBOARD, True)
        assert (pilot.mode, pilot.armed) == (OFFBOARD, True)
        assert m["z"] == pytest.approx(0.0, abs=1e-6) and m["accel_z"] == pytest.approx(GRAVITY)
        stats = px4.stats
        assert stats.heartbeats_sent >= 1 and stats.setpoints_sent > 0
        assert stats.receive.bad_data == stats.receive.foreign == 0
        assert pilot.stats.published > 0  # telemetry flows only once requested
        assert isinstance(px4, Plant)


def wait_for(condition: Callable[[], bool], timeout: float = 1.0) -> bool:
    deadline = time.monotonic() + timeout
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.005)
    return condition()


def test_thrust_is_normalised_clamped_and_arrives_over_mavlink(autopilot: Factory) -> None:
    pilot = autopilot(**QUICK_STREAM_RULE)
    config = adapter_config(f"udpout:127.0.0.1:{pilot.port}", **QUICK_PRESTREAM)
    with Px4Plant(config) as px4:
        px4.reset()
        for thrust_n, normalised in [(MASS * GRAVITY, 0.4), (1e3, 1.0), (-1.0, 0.0)]:
            px4.step(thrust_n)
            assert px4.thrust_setpoint == pytest.approx(normalised)
            assert wait_for(lambda n=normalised: pilot.thrust_setpoint == pytest.approx(n))
        assert px4.stats.thrust_clamped == 2
        with pytest.raises(PlantError, match="not finite"):
            px4.step(float("nan"))
        assert pilot.thrust_setpoint == 0.0
    assert pilot.mode == AUTO_LAND  # on_exit="land"


def test_missing_autopilot_times_out_naming_the_heartbeat() -> None:
    config = adapter_config(f"udpout:127.0.0.1:{free_udp_port()}", connect_timeout_s=0.3)
    started = time.monotonic()
    with pytest.raises(MessageTimeout, match="PX4 HEARTBEAT") as timeout:
        Px4Plant(config).reset()
    assert timeout.value.message == "PX4 HEARTBEAT"
    assert time.monotonic() - started < 2.0


def test_a_refused_offboard_switch_raises_command_rejected(autopilot: Factory) -> None:
    pilot = autopilot(offboard_loss_timeout_s=0.0)  # no setpoint is ever recent enough
    config = adapter_config(f"udpout:127.0.0.1:{pilot.port}", offboard_prestream_s=0.0)
    with Px4Plant(config) as px4, pytest.raises(CommandRejected) as refused:
        px4.reset()
    assert refused.value.command == "MAV_CMD_DO_SET_MODE"
    assert refused.value.result == mavlink2.MAV_RESULT_TEMPORARILY_REJECTED
    assert "MAV_RESULT_TEMPORARILY_REJECTED" in str(refused.value)
    assert pilot.mode != OFFBOARD and not pilot.armed


def test_link_loss_is_detected_within_the_threshold_and_stops_the_stream(
    autopilot: Factory,
) -> None:
    pilot = autopilot(offboard_loss_timeout_s=0.5, **QUICK_STREAM_RULE)
    config = adapter_config(f"udpout:127.0.0.1:{pilot.port}", **QUICK_PRESTREAM)
    threshold = config.link_timeout_s
    with Px4Plant(config) as px4:
        px4.reset()
        fly(px4, 0.5)
        silenced = time.monotonic()
        pilot.set_transmitting(False)
        with pytest.raises(LinkLost, match=SILENCE) as lost:
            fly(px4, 5.0)
        detected = time.monotonic()
        latency = detected - silenced
        last_setpoint = pilot.stats.last_setpoint_at
        # the newest telemetry left the autopilot at most one telemetry period before
        # `silenced`; detection needs it older than the threshold, plus one control period
        assert threshold - 0.02 < latency < threshold + 0.25, latency
        assert last_setpoint is not None and last_setpoint <= detected + 0.01
        assert px4.link_lost == str(lost.value)
        count = pilot.stats.setpoints
        deadline = time.monotonic() + 2.0  # the autopilot drops out of OFFBOARD by itself
        while pilot.mode == OFFBOARD and time.monotonic() < deadline:
            time.sleep(0.02)
        assert pilot.mode == AUTO_LAND
        assert pilot.stats.setpoints == count  # the stream stays stopped
        with pytest.raises(LinkLost):  # latched
            px4.step(pd_height(px4.observe(), 1.0))
        pilot.set_transmitting(True)  # the link returns: close() gets its ACK


def test_pd_height_controller_reaches_and_holds_height_over_mavlink() -> None:
    core = VerticalPointMass(MASS, dt=0.005, gravity=GRAVITY)
    loopback = LoopbackConfig(thrust_model=THRUST, **QUICK_STREAM_RULE)
    config = adapter_config("set by loopback_plant", **QUICK_PRESTREAM)
    with loopback_plant(core, loopback, config) as (px4, pilot):
        px4.reset()
        log = fly(px4, 2.5)
        stalled_from = pilot.stats.max_setpoint_gap_s
        time.sleep(0.3)  # the controller stalls: the stream must go on
        log += fly(px4, 0.5)
        stats = px4.stats
    final = log[-int(0.5 / config.dt) :]
    assert all(abs(m["z"] - 1.0) < 0.03 for m in final), [round(m["z"], 3) for m in final]
    assert abs(pilot.measurement["z"] - 1.0) < 0.03  # the simulated body, not the telemetry
    assert stats.thrust_clamped > 0  # take-off asks for more than the maximum thrust
    gap = pilot.stats.max_setpoint_gap_s
    assert gap < 0.1 and gap == pytest.approx(stalled_from, abs=0.05), gap
    assert stats.missed_deadlines >= stats.overruns >= 1  # the stalled step, resynchronised


def flood(port: int, stop: threading.Event, sent: dict[str, int]) -> None:
    """Send garbage and valid but unwanted MAVLink to 127.0.0.1:``port`` until ``stop``."""
    rng = random.Random(8)

    class Sink:
        def write(self, data: bytes) -> None:
            packets.append(bytes(data))

    packets: list[bytes] = []
    ground_station = mavlink2.MAVLink(Sink(), srcSystem=255, srcComponent=190)
    spoofer = mavlink2.MAVLink(Sink(), srcSystem=42, srcComponent=1)
    autopilot_ids = mavlink2.MAVLink(Sink(), srcSystem=1, srcComponent=1)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        while not stop.is_set():
            packets.clear()
            ground_station.heartbeat_send(
                mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            ground_station.command_ack_send(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 1, 191)
            spoofer.heartbeat_send(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0)
            spoofer.local_position_ned_send(0, 0.0, 0.0, -100.0, 0.0, 0.0, 0.0)
            autopilot_ids.sys_status_send(0, 0, 0, 500, 16000, -1, -1, 0, 0, 0, 0, 0, 0)
            autopilot_ids.local_position_ned_send(0, 0.0, 0.0, float("nan"), 0.0, 0.0, 0.0)
            for packet in packets:
                sock.sendto(packet, ("127.0.0.1", port))
                sent["valid"] += 1
            for _ in range(20):
                garbage = bytearray(rng.randbytes(rng.randint(1, 280)))
                garbage[0] = rng.choice((0xFD, 0xFE, garbage[0]))
                sock.sendto(bytes(garbage), ("127.0.0.1", port))
                sent["garbage"] += 1
            time.sleep(0.002)


def test_garbage_flood_is_ignored_and_counted(autopilot: Factory) -> None:
    port = free_udp_port()  # the adapter listens, the autopilot sends to it (like PX4 SITL)
    pilot = autopilot(connection=f"udpout:127.0.0.1:{port}", **QUICK_STREAM_RULE)
    config = adapter_config(f"udpin:127.0.0.1:{port}", **QUICK_PRESTREAM)
    stop, sent = threading.Event(), {"valid": 0, "garbage": 0}
    flooder = threading.Thread(target=flood, args=(port, stop, sent))
    with Px4Plant(config) as px4:
        px4.reset()
        flooder.start()
        try:
            log = fly(px4, 2.5)
        finally:
            stop.set()
            flooder.join(5.0)
        counts = px4.stats.receive
        assert px4.link_lost is None
    assert sent["garbage"] > 1000 and sent["valid"] > 300
    assert counts.bad_data > 100 and counts.foreign > 100
    assert counts.unexpected > 50 and counts.invalid > 50
    assert all(-0.01 < m["z"] < 1.5 for m in log)  # the spoofed z = 100 m never got in
    assert abs(log[-1]["z"] - 1.0) < 0.05
    assert pilot.armed or pilot.mode == AUTO_LAND


def test_pogox_mujoco_plant_as_physics_core_tracks_like_the_direct_run() -> None:
    """The PogoX MuJoCo plant (rigid ground) under the same PD take-off and hover,
    once stepped directly and once through the loopback autopilot over MAVLink."""
    robot, sim = RobotParams(), SimulationParams()
    thrust = ThrustModel(robot.thrust_max(sim.gravity))
    steps, standing = 400, 0.5  # 2 s of control; z0 = leg length: standing on the foot

    def hover(m: Measurement) -> float:
        return robot.mass * (sim.gravity + 16.0 * (1.0 - m["z"]) - 8.0 * m["zdot"])

    direct = make_plant(robot, RigidTerrain(), sim)
    m = direct.reset({"z": standing})
    for _ in range(200):  # settle on the leg, as during the loopback handshake
        direct.step(0.0)
    m, direct_z = direct.observe(), []
    for _ in range(steps):
        direct.step(min(max(hover(m), 0.0), thrust.max_thrust_n))
        m = direct.observe()
        direct_z.append(m["z"])

    loopback = LoopbackConfig(thrust_model=thrust, initial_height_m=standing, **QUICK_STREAM_RULE)
    config = adapter_config("", thrust_model=thrust, dt=sim.dt, **QUICK_PRESTREAM)
    with loopback_plant(make_plant(robot, RigidTerrain(), sim), loopback, config) as (px4, _):
        m, loop_z = px4.reset(), []
        for _ in range(steps):
            px4.step(hover(m))
            m = px4.observe()
            loop_z.append(m["z"])

    direct_z, loop_z = np.asarray(direct_z), np.asarray(loop_z)
    assert np.all(np.abs(direct_z[-100:] - 1.0) < 0.03)
    assert np.all(np.abs(loop_z[-100:] - 1.0) < 0.03)
    assert np.sqrt(np.mean((loop_z - direct_z) ** 2)) < 0.03
    assert np.max(np.abs(loop_z - direct_z)) < 0.08


def test_held_core_waits_at_its_initial_state_until_armed_in_offboard() -> None:
    """Held by hand at 1 m through the pre-stream and the mode switch, then released."""
    core = VerticalPointMass(MASS, dt=0.005, gravity=GRAVITY)
    loopback = LoopbackConfig(
        thrust_model=THRUST, initial_height_m=1.0, hold_until_offboard=True, **QUICK_STREAM_RULE
    )
    hover = adapter_config("", initial_thrust_n=MASS * GRAVITY, **QUICK_PRESTREAM)
    with loopback_plant(core, loopback, hover) as (px4, pilot):
        assert wait_for(lambda: pilot.stats.published > 0)
        assert pilot.held and pilot.stats.physics_steps == 0  # publishing, not stepping
        m = px4.reset()  # 0.4 s of pre-stream at 0 N would have dropped it 0.8 m
        assert not pilot.held
        assert m["z"] == pytest.approx(1.0, abs=1e-3) and core.z == pytest.approx(1.0, abs=1e-3)
        assert pilot.stats.physics_steps > 0
        fly(px4, 0.3, target=1.2)
        assert pilot.measurement["z"] > 1.01
