"""The PX4 adapter through a fault-injecting UDP proxy (tests/px4/faults.py) to the loopback.

The loopback flies a 1 kg point mass, held at 1 m until armed in OFFBOARD, and
the adapter holds it there with a PD loop at 100 Hz (telemetry at 100 Hz).
Every case asserts its documented outcome:

==========================================  ==========================================
faults (seeded, the same every run)         outcome
==========================================  ==========================================
loss 1 %, 10 %, 30 % (slow) both ways,      keeps flying (commands resent)
from open()
delay 20 ms both ways                       keeps flying
jitter 0-40 ms downlink, 500 steps          keeps flying, ``observe().time`` never
                                            goes backwards, out-of-order samples
                                            dropped and counted (``stale``)
duplicates 20 % both ways                   keeps flying, duplicates counted stale
reordered pairs 20 % both ways              keeps flying
corruption 5 % both ways                    keeps flying, corrupt packets counted
one (slow), two lost autopilot HEARTBEATs   keeps flying
HEARTBEAT gone, telemetry flowing           ``LinkLost`` naming the HEARTBEAT after
                                            ``heartbeat_timeout_s``
cut 0.3 s                                   keeps flying
cut 1 s                                     ``LinkLost`` within ``link_timeout_s``
                                            plus one period, setpoints stop
foreign PX4s (systems 2, 42, 255), target   keeps flying, foreign messages counted
named or already chosen
foreign PX4 at open(), no target named      ``AmbiguousAutopilot`` listing them
garbage datagrams                           keeps flying, counted as bad data
==========================================  ==========================================

and every case ends disarmed (the adapter asks to land, the loopback's land
detector disarms). Waits are bounded and end on their condition. The two
slow cases (``-m slow``) are covered by faster ones in the default run: 10 %
loss, two lost heartbeats.
"""

from __future__ import annotations

import itertools
import random
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import pytest

from hybrid_deepc.plants import LinkLost, Measurement
from hybrid_deepc.plants.point_mass import VerticalPointMass
from hybrid_deepc.plants.px4 import (
    AmbiguousAutopilot,
    LoopbackAutopilot,
    LoopbackConfig,
    Px4Config,
    Px4Plant,
    ThrustModel,
)
from hybrid_deepc.plants.px4.link import mavlink2
from hybrid_deepc.plants.px4.modes import OFFBOARD
from tests.px4.faults import HEARTBEAT_ID, NO_FAULTS, SILENCE, FaultProxy, Faults

# PX4 over MAVLink in real time: each case flies seconds of wall time whatever the machine
pytestmark = pytest.mark.integration

MASS, GRAVITY = 1.0, 9.81
THRUST = ThrustModel(max_thrust_n=2.5 * MASS * GRAVITY)
DT = 0.01
TARGET_M = 1.0


@pytest.fixture(autouse=True)
def no_leftover_threads() -> Iterator[None]:
    yield
    left = [t.name for t in threading.enumerate() if t.name.startswith(("px4-", "fault-"))]
    assert not left, f"threads still running: {left}"


@dataclass
class Rig:
    pilot: LoopbackAutopilot
    proxy: FaultProxy
    px4: Px4Plant


@contextmanager
def rig(
    uplink: Faults = NO_FAULTS,
    downlink: Faults = NO_FAULTS,
    seed: int = 0,
    **adapter: object,
) -> Iterator[Rig]:
    """Loopback <- proxy <- adapter; faults from the start; everything stopped on exit."""
    loopback = LoopbackConfig(
        thrust_model=THRUST,
        initial_height_m=TARGET_M,
        hold_until_offboard=True,
        land_detector_s=0.1,
        disarm_after_landing_s=0.1,
    )
    settings: dict[str, object] = {
        "thrust_model": THRUST,
        "dt": DT,
        "telemetry_rate_hz": 100.0,
        "initial_thrust_n": MASS * GRAVITY,
        "offboard_prestream_s": 0.4,
        "connect_timeout_s": 6.0,
        "command_timeout_s": 0.3,
        "target_system": 1,
    }
    settings.update(adapter)
    with LoopbackAutopilot(VerticalPointMass(MASS, dt=0.005, gravity=GRAVITY), loopback) as pilot:
        with FaultProxy(pilot.port, seed, uplink, downlink) as proxy:
            px4 = Px4Plant(Px4Config(connection=f"udpout:127.0.0.1:{proxy.port}", **settings))
            try:
                yield Rig(pilot, proxy, px4)
            finally:
                px4.close()
                # the adapter asked to land (or PX4 failed safe): the land detector disarms
                disarmed = wait_for(lambda: not pilot.armed, 8.0)
            assert disarmed, f"still armed at the end, mode {pilot.mode.name}"
        assert pilot.error is None


def wait_for(condition: Callable[[], bool], timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            return condition()
        time.sleep(0.01)
    return True


def hover(px4: Px4Plant, steps: int, until: Callable[[], bool] | None = None) -> list[Measurement]:
    """PD height control at TARGET_M for ``steps`` periods (or until ``until()``)."""
    m, log = px4.observe(), []
    for _ in range(steps):
        px4.step(MASS * (GRAVITY + 16.0 * (TARGET_M - m["z"]) - 8.0 * m["zdot"]))
        m = px4.observe()
        log.append(m)
        if until is not None and until():
            break
    return log


def assert_kept_flying(setup: Rig, log: list[Measurement]) -> None:
    assert setup.px4.link_lost is None
    assert (setup.pilot.mode, setup.pilot.armed) == (OFFBOARD, True)
    assert all(abs(m["z"] - TARGET_M) < 0.1 for m in log), min(log, key=lambda m: m["z"])
    assert abs(setup.pilot.measurement["z"] - TARGET_M) < 0.1  # the body, not the telemetry


@pytest.mark.parametrize(
    "loss",
    [0.01, 0.10, pytest.param(0.30, marks=pytest.mark.slow)],  # 30 %: 15-20 s
)
def test_packet_loss_both_ways_from_the_start_keeps_flying(loss: float) -> None:
    faults = Faults(drop=loss)
    with rig(faults, faults, command_retries=8) as setup:
        setup.px4.reset()  # open() and the mode switch through the lossy link
        log = hover(setup.px4, 200)
        assert_kept_flying(setup, log)
        counts = setup.proxy.counts
        assert counts["down dropped"] > 0.5 * loss * counts["down forwarded"]
        assert counts["up dropped"] > 0.5 * loss * counts["up forwarded"]


def test_twenty_milliseconds_of_delay_both_ways_keeps_flying() -> None:
    with rig(Faults(delay_s=0.02), Faults(delay_s=0.02)) as setup:
        setup.px4.reset()
        assert_kept_flying(setup, hover(setup.px4, 150))


def test_jitter_drops_out_of_order_samples_and_time_never_goes_backwards() -> None:
    with rig(downlink=Faults(jitter_s=0.04)) as setup:
        setup.px4.reset()
        log = hover(setup.px4, 500)
        assert_kept_flying(setup, log)
        times = [m.time for m in log]
        assert all(later >= earlier for earlier, later in itertools.pairwise(times))
        assert times[-1] - times[0] > 0.8 * 499 * DT  # time did advance
        assert setup.px4.stats.receive.stale > 100  # out-of-order samples, dropped


def test_duplicates_are_dropped_as_stale_and_flight_goes_on() -> None:
    with rig(Faults(duplicate=0.2), Faults(duplicate=0.2)) as setup:
        setup.px4.reset()
        assert_kept_flying(setup, hover(setup.px4, 150))
        assert setup.px4.stats.receive.stale > 0.5 * setup.proxy.counts["down duplicated"] > 50


def test_reordered_pairs_keep_flying() -> None:
    with rig(Faults(reorder=0.2), Faults(reorder=0.2)) as setup:
        setup.px4.reset()
        assert_kept_flying(setup, hover(setup.px4, 150))
        assert setup.proxy.counts["down reordered"] > 50


def test_five_percent_corruption_keeps_flying_and_is_counted() -> None:
    with rig(Faults(corrupt=0.05), Faults(corrupt=0.05), command_retries=8) as setup:
        setup.px4.reset()
        assert_kept_flying(setup, hover(setup.px4, 200))
        assert setup.px4.stats.receive.bad_data > 0.5 * setup.proxy.counts["down corrupted"] > 5


@pytest.mark.parametrize("lost", [pytest.param(1, marks=pytest.mark.slow), 2])  # 2 covers 1
def test_lost_heartbeats_do_not_end_the_flight(lost: int) -> None:
    with rig() as setup:
        setup.px4.reset()
        proxy = setup.proxy
        proxy.drop_next(HEARTBEAT_ID, lost)
        # fly until the heartbeat after the lost ones went through, then half a second more
        log = hover(
            setup.px4,
            round((lost + 2.5) / DT),
            until=lambda: (
                len(proxy.forced_drops) == lost
                and any(t > proxy.forced_drops[-1] for t in proxy.heartbeats_forwarded)
            ),
        )
        log += hover(setup.px4, 50)
        assert len(proxy.forced_drops) == lost
        gap = proxy.heartbeats_forwarded[-1] - max(
            t for t in proxy.heartbeats_forwarded if t < proxy.forced_drops[0]
        )
        assert gap > lost + 0.5  # the adapter really went that long without a heartbeat
        assert_kept_flying(setup, log)


def test_heartbeat_gone_with_telemetry_flowing_is_link_lost_after_its_timeout() -> None:
    with rig() as setup:
        px4 = setup.px4
        px4.reset()
        setup.proxy.drop_next(HEARTBEAT_ID, 1000)
        started = time.monotonic()
        with pytest.raises(LinkLost, match="HEARTBEAT") as lost:
            hover(px4, round(10.0 / DT))
        waited = time.monotonic() - started
        # the newest heartbeat arrived up to one beat (1 s) before the drops began
        timeout = px4.config.heartbeat_timeout_s
        assert timeout - 1.05 < waited < timeout + 0.5, waited
        assert "threshold 3.500 s" in str(lost.value)
        setup.proxy.drop_next(HEARTBEAT_ID, 0)


def test_a_short_cut_keeps_flying() -> None:
    with rig() as setup:
        setup.px4.reset()
        hover(setup.px4, 50)
        setup.proxy.cut(0.3)
        assert_kept_flying(setup, hover(setup.px4, 150))


def test_a_long_cut_is_link_lost_within_the_timeout_plus_one_period() -> None:
    with rig() as setup:
        px4, pilot = setup.px4, setup.pilot
        px4.reset()
        hover(px4, 50)
        started = setup.proxy.cut(1.0)
        with pytest.raises(LinkLost, match=SILENCE):
            hover(px4, 300)
        latency = time.monotonic() - started
        timeout = px4.config.link_timeout_s
        # the newest telemetry left up to one telemetry period before the cut; the check
        # runs every control period (plus the scheduling slack of a loaded machine)
        assert timeout - 0.02 < latency < timeout + DT + 0.15, latency
        setpoints = pilot.stats.setpoints
        assert wait_for(lambda: pilot.mode != OFFBOARD, 5.0)  # PX4's offboard loss failsafe
        assert pilot.stats.setpoints == setpoints  # the stream stayed stopped


def foreign_px4s() -> list[bytes]:
    """HEARTBEATs and telemetry of PX4 quadrotors with other system ids (2, 42, 255)."""
    packets: list[bytes] = []

    class Sink:
        def write(self, data: bytes) -> None:
            packets.append(bytes(data))

    for system in (2, 42, 255):
        other = mavlink2.MAVLink(Sink(), srcSystem=system, srcComponent=1)
        other.heartbeat_send(mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_PX4, 0, 0, 0)
        other.local_position_ned_send(10**9, 0.0, 0.0, -100.0, 0.0, 0.0, 0.0)
    return packets


@pytest.mark.parametrize("target_system", [1, None])
def test_foreign_px4s_in_flight_are_ignored_and_counted(target_system: int | None) -> None:
    with rig(target_system=target_system) as setup:
        setup.px4.reset()
        setup.proxy.inject(50.0, foreign_px4s)
        log = hover(setup.px4, 200)
        setup.proxy.inject(1.0, None)
        assert_kept_flying(setup, log)  # the spoofed z = 100 m never got in
        assert setup.px4.stats.receive.foreign > 100


def test_several_px4s_at_open_without_a_target_is_an_error_naming_them() -> None:
    with rig(target_system=None) as setup:
        setup.proxy.inject(5.0, foreign_px4s)
        with pytest.raises(AmbiguousAutopilot) as ambiguous:
            setup.px4.open()
        setup.proxy.inject(1.0, None)
        described = " ".join(ambiguous.value.candidates)
        for system in (1, 2, 42, 255):
            assert f"system {system} component 1" in described
        assert not setup.pilot.armed


def test_foreign_px4s_at_open_with_the_target_named_keep_flying() -> None:
    with rig(target_system=1) as setup:
        setup.proxy.inject(5.0, foreign_px4s)
        setup.px4.reset()
        log = hover(setup.px4, 100)
        setup.proxy.inject(1.0, None)
        assert_kept_flying(setup, log)


def test_garbage_datagrams_are_counted_and_flight_goes_on() -> None:
    rng = random.Random(3)

    def garbage() -> list[bytes]:
        datagrams = []
        for _ in range(5):
            data = bytearray(rng.randbytes(rng.randint(1, 280)))
            data[0] = rng.choice((0xFD, 0xFE, data[0]))
            datagrams.append(bytes(data))
        return datagrams

    with rig() as setup:
        setup.px4.reset()
        setup.proxy.inject(200.0, garbage)
        log = hover(setup.px4, 200)
        setup.proxy.inject(1.0, None)
        assert_kept_flying(setup, log)
        assert setup.px4.stats.receive.bad_data > 500
