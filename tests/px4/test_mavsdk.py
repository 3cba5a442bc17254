"""The loopback autopilot against an independent MAVLink stack: MAVSDK (its native binding).

MAVSDK connects as PX4 SITL's clients do (it listens, the autopilot sends to
it) and must take the loopback for PX4: discovery, telemetry, arming, an
OFFBOARD attitude-and-thrust flight written with MAVSDK's own API, HOLD, land
and disarm, every step asserted. The physics core is a 1 kg point mass.
"""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator

import pytest

from hybrid_deepc.plants.point_mass import VerticalPointMass
from hybrid_deepc.plants.px4 import LoopbackAutopilot, LoopbackConfig, ThrustModel
from hybrid_deepc.plants.px4.loopback_streams import PX4_NORMAL_STREAMS
from hybrid_deepc.plants.px4.modes import AUTO_LAND, AUTO_LOITER, OFFBOARD

mavsdk = pytest.importorskip("mavsdk", reason="MAVSDK is in the dev extra")
from mavsdk.plugins.action import Action, ActionError, ActionResult  # noqa: E402
from mavsdk.plugins.info import Info  # noqa: E402
from mavsdk.plugins.offboard import Attitude, Offboard, OffboardError, OffboardResult  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

# MAVSDK against the loopback over MAVLink in real time (seconds of wall time)
pytestmark = pytest.mark.integration

MASS, GRAVITY, MAX_THRUST = 1.0, 9.81, 25.0
THRUST = ThrustModel(MAX_THRUST)
#: Generous bounds for a loaded machine; every wait returns as soon as its condition holds.
WAIT_S = 10.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def wait_until(condition: Callable[[], bool], timeout: float = WAIT_S) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return condition()
        time.sleep(0.02)
    return True


Connect = Callable[..., tuple[object, LoopbackAutopilot]]


@pytest.fixture
def connect() -> Iterator[Connect]:
    """A loopback autopilot sending to a MAVSDK instance that listens on a free port."""
    opened: list[tuple[object, LoopbackAutopilot]] = []

    def start(component: object, **overrides: object) -> tuple[object, LoopbackAutopilot]:
        port = free_udp_port()
        config = LoopbackConfig(
            thrust_model=THRUST, connection=f"udpout:127.0.0.1:{port}", **overrides
        )
        pilot = LoopbackAutopilot(VerticalPointMass(MASS, dt=0.005, gravity=GRAVITY), config)
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(component))
        opened.append((sdk, pilot))
        connected = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        assert connected == mavsdk.ConnectionResult.SUCCESS
        pilot.start()
        return sdk, pilot

    yield start
    for sdk, pilot in opened:
        sdk.destroy()
        pilot.stop()
        assert pilot.error is None


@pytest.mark.parametrize(
    ("component", "streams"),
    [("COMPANION_COMPUTER", None), ("GROUND_STATION", PX4_NORMAL_STREAMS)],
)
def test_mavsdk_discovers_the_loopback_as_px4_and_reads_its_telemetry(
    connect: Connect, component: str, streams: dict[str, float] | None
) -> None:
    overrides = {} if streams is None else {"default_streams": streams}
    sdk, pilot = connect(getattr(mavsdk.ComponentType, component), **overrides)
    system = sdk.first_autopilot(WAIT_S)
    assert system is not None and system.has_autopilot()
    assert system.get_system_id() == 1 and 1 in system.component_ids()
    version = Info(system).get_version()  # AUTOPILOT_VERSION through REQUEST_MESSAGE
    assert (version.flight_sw_major, version.flight_sw_minor) == (1, 15)
    telemetry = Telemetry(system)
    # PX4 streams by default: nothing was requested yet
    assert wait_until(lambda: math.isfinite(telemetry.position().relative_altitude_m))
    position = telemetry.position()
    assert position.latitude_deg == pytest.approx(47.397742, abs=1e-6)
    assert position.longitude_deg == pytest.approx(8.545594, abs=1e-6)
    assert position.relative_altitude_m == pytest.approx(0.0, abs=1e-3)
    assert position.absolute_altitude_m == pytest.approx(488.0, abs=1e-2)
    assert wait_until(lambda: math.isfinite(telemetry.attitude_quaternion().w))
    q = telemetry.attitude_quaternion()
    assert (q.w, q.x, q.y, q.z) == pytest.approx((1.0, 0.0, 0.0, 0.0), abs=1e-6)
    assert wait_until(lambda: telemetry.landed_state() == LandedState.ON_GROUND)
    assert not telemetry.in_air() and not telemetry.armed()
    assert telemetry.flight_mode() == FlightMode.HOLD  # PX4's AUTO.LOITER
    assert wait_until(lambda: math.isfinite(telemetry.battery().voltage_v))
    battery = telemetry.battery()
    assert battery.voltage_v == pytest.approx(16.0) and battery.remaining_percent == 90.0
    assert wait_until(lambda: telemetry.health().is_armable)
    health = telemetry.health()
    assert health.is_gyrometer_calibration_ok and health.is_accelerometer_calibration_ok
    for set_rate in (
        telemetry.set_rate_position,
        telemetry.set_rate_attitude_quaternion,
        telemetry.set_rate_landed_state,
        telemetry.set_rate_in_air,
        telemetry.set_rate_battery,
        telemetry.set_rate_velocity_ned,
    ):
        set_rate(20.0)  # raises TelemetryError unless the autopilot accepted it
    assert pilot.error is None


def test_mavsdk_arms_flies_offboard_attitude_and_thrust_holds_lands_and_disarms(
    connect: Connect,
) -> None:
    sdk, pilot = connect(mavsdk.ComponentType.COMPANION_COMPUTER, disarm_after_landing_s=None)
    system = sdk.first_autopilot(WAIT_S)
    assert system is not None
    telemetry, action, offboard = Telemetry(system), Action(system), Offboard(system)
    telemetry.set_rate_position(50.0)
    telemetry.set_rate_velocity_ned(50.0)
    assert wait_until(lambda: telemetry.landed_state() == LandedState.ON_GROUND)

    def height() -> float:
        return telemetry.position().relative_altitude_m

    def fly_to(target: Callable[[float], float], seconds: float) -> list[tuple[float, float]]:
        """PD height control with gravity compensation through MAVSDK's telemetry and offboard."""
        started, log = time.monotonic(), []
        while (elapsed := time.monotonic() - started) < seconds:
            z, vz = height(), -telemetry.velocity_ned().down_m_s
            thrust = MASS * (GRAVITY + 16.0 * (target(elapsed) - z) - 8.0 * vz) / MAX_THRUST
            offboard.set_attitude(Attitude(0.0, 0.0, 0.0, min(max(thrust, 0.0), 1.0)))
            log.append((elapsed, z))
            time.sleep(0.02)
        return log

    action.arm()
    assert wait_until(lambda: telemetry.armed()) and pilot.armed
    with pytest.raises(OffboardError) as no_setpoint:
        offboard.start()
    assert no_setpoint.value.result == OffboardResult.NO_SETPOINT_SET

    offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.0))
    offboard.start()  # one setpoint younger than COM_OF_LOSS_T is enough for PX4
    assert wait_until(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD)
    assert pilot.mode == OFFBOARD

    hover = fly_to(lambda _: 1.0, 3.0)
    assert max(z for _, z in hover) > 0.9
    assert all(abs(z - 1.0) < 0.1 for t, z in hover if t > 2.0), hover[-10:]
    assert wait_until(lambda: telemetry.in_air())
    assert telemetry.landed_state() == LandedState.IN_AIR
    assert abs(pilot.measurement["z"] - 1.0) < 0.1  # the simulated body, not the telemetry
    with pytest.raises(ActionError) as refused:  # PX4 refuses to disarm in the air
        action.disarm()
    assert refused.value.result == ActionResult.COMMAND_DENIED
    assert pilot.armed

    fly_to(lambda t: 1.0 - 0.8 * t, 2.5)  # descend at 0.8 m/s into the ground
    assert wait_until(lambda: telemetry.landed_state() == LandedState.ON_GROUND)
    offboard.stop()
    assert wait_until(lambda: telemetry.flight_mode() == FlightMode.HOLD)
    assert pilot.mode == AUTO_LOITER
    action.land()
    assert wait_until(lambda: telemetry.flight_mode() == FlightMode.LAND)
    assert pilot.mode == AUTO_LAND
    action.disarm()
    assert wait_until(lambda: not telemetry.armed()) and not pilot.armed
    assert pilot.stats.setpoints > 100
