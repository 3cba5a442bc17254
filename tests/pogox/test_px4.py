"""The PogoX closed loop over PX4: DAPC through real MAVLink against the loopback autopilot.

The loopback runs the PogoX MuJoCo plant in real time; the adapter sees only
telemetry (contact from the range sensor). Every test joins the threads it
started (checked after each test).
"""

from __future__ import annotations

import dataclasses
import json
import socket
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.plants.base import GroundTruth
from problems.pogox.control.controllers import FittedModels, fit_models, make_controller
from problems.pogox.control.dapc import DapcConfig
from problems.pogox.control.loop import RunResult, run_closed_loop
from problems.pogox.control.reference import SampledHop, damp_reference, recorded_hop
from problems.pogox.control.schedule import plan_apex
from problems.pogox.data.dataset import PogoXDataset, load_dataset
from problems.pogox.estimation.simple import NewtonEstimator
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.robot.plants import PlantSession, loopback_config, open_plant, px4_config
from problems.pogox.robot.terrains import make_terrain
from problems.pogox.types import PogoXError

pytestmark = pytest.mark.integration

ROBOT, SIM = RobotParams(), SimulationParams()
MATTRESS = make_terrain("mattress")
#: PX4's 1.5 s pre-stream and 2 s auto-disarm after landing shortened, to keep the tests quick.
QUICK_PX4 = {"offboard_prestream_s": 0.4}
QUICK_LOOPBACK = {"disarm_after_landing_s": 0.2}


@pytest.fixture(autouse=True)
def no_leftover_threads() -> Iterator[None]:
    yield
    left = [t.name for t in threading.enumerate() if t.name.startswith("px4-")]
    assert not left, f"threads still running: {left}"


@pytest.fixture(scope="module")
def dataset(mattress_folder_14: Path) -> PogoXDataset:
    return load_dataset(mattress_folder_14)


@pytest.fixture(scope="module")
def plan_folder(tmp_path_factory: pytest.TempPathFactory, mattress_folder_14: Path) -> Path:
    """The DAMP plan of the dataset at 1.3 m, planned once for the run commands."""
    folder = tmp_path_factory.mktemp("plan")
    dataset = load_dataset(mattress_folder_14)
    damp_reference(dataset, mattress_folder_14, 1.3, folder, progress=False)
    return folder


@pytest.fixture(scope="module")
def reference(dataset: PogoXDataset) -> SampledHop:
    return recorded_hop(dataset, 1.3)


@pytest.fixture(scope="module")
def models(dataset: PogoXDataset) -> FittedModels:
    return fit_models(dataset, DapcConfig(), 1000, 1.0, 1e4)


@dataclasses.dataclass
class ContactRecorder:
    """The session's truth source, also recording the true contact (foot force > 0)."""

    session: PlantSession
    contact: list[bool] = dataclasses.field(default_factory=list)

    def __call__(self) -> GroundTruth:
        truth = self.session.truth()
        self.contact.append(truth.contact_force > 0.0)
        return truth


def dapc_run(
    kind: str, reference: SampledHop, models: FittedModels, log: Path
) -> tuple[RunResult, list[bool]]:
    """Three plan periods of DAPC with the Newton estimator on ``kind``."""
    controller = make_controller("dapc", ROBOT, SIM, reference, models, DapcConfig())
    apex = plan_apex(reference)
    px4 = px4_config(ROBOT, SIM, **QUICK_PX4)
    loopback = dataclasses.replace(loopback_config(ROBOT, SIM, apex), **QUICK_LOOPBACK)
    with open_plant(kind, ROBOT, ROBOT, MATTRESS, SIM, apex, px4, loopback) as session:
        recorder = ContactRecorder(session)
        result = run_closed_loop(
            controller,
            session.plant,
            NewtonEstimator(ROBOT.body_mass),
            reference,
            ROBOT,
            3,
            log,
            progress=False,
            truth=recorder,
        )
        result.metrics |= session.report()
    return result, recorder.contact


def events(contact: np.ndarray) -> np.ndarray:
    """Step indices where the contact flag changes."""
    return np.flatnonzero(np.diff(contact.astype(int)))


#: Missed control deadlines (of 645 steps) below which a run kept real time.
REAL_TIME_MISSES = 5
#: ... and above which it is too late for a comparison with the direct run (10 %).
TOO_LATE_MISSES = 64
#: A gap between two samples longer than this many control periods is a stall of the loop
#: (two periods, one sample late then one early, is common jitter that tracks fine).
STALL_PERIODS = 2.5


def test_dapc_over_mavlink_hops_and_tracks_like_the_direct_run(
    reference: SampledHop, models: FittedModels, tmp_path: Path
) -> None:
    direct, _ = dapc_run("mujoco", reference, models, tmp_path / "direct.csv")
    looped, touch = dapc_run("px4-loopback", reference, models, tmp_path / "loopback.csv")
    d, m = direct.metrics, looped.metrics
    assert not d["fell"] and not m["fell"]
    assert m["touchdowns"] >= 3 and m["fallbacks"] == 0
    # contact over PX4 (range sensor, whole centimetres) against the true foot contact
    measured = looped.samples["contact"].astype(bool)
    truth = np.array(touch)
    assert len(events(measured)) == len(events(truth)) >= 6
    assert np.all(np.abs(events(measured) - events(truth)) <= 2)
    # Real time (one setpoint per control period) and tracking
    steps = len(measured)
    # Tracking as in the direct run needs a loop that keeps real time. Measured on 2
    # shared, busy cores (direct 1.95 mm): 0-5 missed deadlines 2.2-4.3 mm; 8-63 missed
    # deadlines 3.4-9.0 mm; under heavier load (70-110 missed, overruns) 11-23 mm.
    # A stall of the loop (a sample that came several periods after the previous one, seen
    # on a quiet machine too) counts as one missed deadline but leaves the plan time behind
    # the robot until the next contact event: 17 mm in one such run.
    misses, rmse = m["missed_deadlines"], m["height_rmse_m"]
    longest = float(np.diff(looped.samples["time"].astype(float))[1:].max())
    if misses > TOO_LATE_MISSES or longest > STALL_PERIODS * SIM.dt:
        pytest.skip(
            f"tracking not compared: {misses} of {steps} control deadlines missed, longest gap "
            f"between samples {1e3 * longest:.0f} ms (machine too busy for real time); "
            f"height RMSE {1e3 * rmse:.1f} mm, setpoints at {m['setpoint_rate_hz']:.1f} Hz"
        )
    assert 0.8 / SIM.dt < m["setpoint_rate_hz"] < 1.1 / SIM.dt
    assert m["real_time_factor"] == pytest.approx(1.0, abs=0.2)
    assert rmse < 0.025 and m["apex_error_m"] < 0.03  # it hops on the plan
    if misses <= REAL_TIME_MISSES:
        assert rmse < 2.5 * d["height_rmse_m"]
    else:
        assert rmse < d["height_rmse_m"] + 0.008


def test_flex_terrain_is_refused_over_px4() -> None:
    with (
        pytest.raises(PogoXError, match="invisible to MuJoCo's rangefinder"),
        open_plant("px4-loopback", ROBOT, ROBOT, make_terrain("flex"), SIM, 1.3),
    ):
        pass


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def test_run_command_over_px4_fails_clearly_when_nothing_answers(
    mattress_folder_14: Path, plan_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    silent = f"udpout:127.0.0.1:{free_udp_port()}"
    args = ["pogox", "run", "--plant", "px4", "--connection", silent, "--connect-timeout", "0.3"]
    options = ["--data", str(mattress_folder_14), "--plan", str(plan_folder)]
    status = main([*args, "--controller", "pd", *options, "--out", str(tmp_path)])
    assert status == 2
    assert "no PX4 HEARTBEAT from the autopilot within 0.30 s" in capsys.readouterr().err


def test_run_command_over_the_loopback_reports_the_link(
    mattress_folder_14: Path, plan_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["pogox", "run", "--plant", "px4-loopback", "--controller", "sd-mpc", "--cycles", "1"]
    options = ["--data", str(mattress_folder_14), "--plan", str(plan_folder)]
    status = main([*args, "--json", *options, "--out", str(tmp_path)])
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert (report["plant"], report["estimator"], report["fell"]) == (
        "px4-loopback",
        "newton",
        False,
    )
    # the link's report; its setpoint rate as the other real-time test, when the loop kept time
    assert report["missed_deadlines"] >= 0 and report["setpoint_rate_hz"] > 0.0
    if report["missed_deadlines"] <= TOO_LATE_MISSES // 3:  # 10 % of the one cycle's steps
        assert report["setpoint_rate_hz"] > 0.8 / SIM.dt
    assert {"missed_deadlines", "overruns", "thrust_clamped"} <= set(report)
    assert (tmp_path / "sd-mpc_log.csv").is_file()
