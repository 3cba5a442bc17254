"""Online adaptation of the MPCs' ground models, its guards in the loop, and re-planning."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from problems.pogox.control.adaptation import AdaptationConfig, GroundAdaptation
from problems.pogox.control.controllers import FittedModels, fit_models, make_controller
from problems.pogox.control.dapc import DapcConfig, HybridMPCController
from problems.pogox.control.reference import PlannedHop, SampledHop, recorded_hop
from problems.pogox.control.replan import (
    BackgroundReplanner,
    ReplanRequest,
    plan_force_change,
    replan,
)
from problems.pogox.control.schedule import HopClock, contact_schedule
from problems.pogox.data.dataset import load_dataset
from problems.pogox.ground.spring_damper import SpringDamperGround, SpringDamperModel
from problems.pogox.planning.hop_plan import HopPlan
from problems.pogox.planning.nlp import HopSettings
from problems.pogox.robot.params import RobotParams, SimulationParams
from problems.pogox.types import EstimatedState

pytestmark = pytest.mark.integration

ROBOT, SIM = RobotParams(), SimulationParams()
#: A stiffer terrain than the mattress: the law the synthetic contacts obey (N/m, N s/m, N).
NEW_LAW = (900.0, 5.0, 3.0)


@pytest.fixture(scope="module")
def models(mattress_folder: Path) -> FittedModels:
    return fit_models(load_dataset(mattress_folder), DapcConfig(), 1000, 1.0, 1e4)


@pytest.fixture(scope="module")
def reference(mattress_folder: Path) -> SampledHop:
    return recorded_hop(load_dataset(mattress_folder), 1.3)


def contact_states(law: tuple[float, float, float], dead: bool = False) -> list[EstimatedState]:
    """One contact of 30 samples whose force obeys ``law`` (or reads 0: a dead sensor), then
    20 flight samples."""
    k, c, f0 = law
    phase = np.linspace(0.0, np.pi, 30)
    deformation, rate = -0.1 * np.sin(phase), -0.1 * np.pi / 0.15 * np.cos(phase)
    states = [
        EstimatedState(0.0, ROBOT.z_nominal + d, v, 0.0 if dead else -k * d - c * v + f0, True)
        for d, v in zip(deformation, rate, strict=True)
    ]
    return states + [EstimatedState(0.0, 1.0, 1.0, 0.0, False)] * 20


def ground_solution(controller: HybridMPCController) -> dict[str, np.ndarray]:
    """The MPC's ground-phase signals over a horizon all in contact, from a stance state."""
    clock = HopClock(1.0, 0.3, 0.9, SIM.dt)
    clock.reset(0.5, True)
    state = EstimatedState(0.0, ROBOT.z_nominal - 0.02, -0.5, 40.0, True)
    controller.step(state, clock)
    solution = controller.solver.solve(schedule=contact_schedule(True, 20, 20))
    assert solution.found
    return {name: solution[name][:, 0] for name in ("zg", "zdotg", "Fg")}


def test_sd_mpc_learns_a_new_law_and_its_qp_follows_without_recompiling(
    models: FittedModels, reference: SampledHop
) -> None:
    controller = make_controller("sd-mpc", ROBOT, SIM, reference, models, DapcConfig())
    compiled = controller.solver.compiled.A.nnz
    config = AdaptationConfig(forgetting=0.9)
    adaptation = GroundAdaptation(controller, models.trajectories, config)
    for _ in range(8):
        for state in contact_states(NEW_LAW):
            adaptation.add_sample(state)
        adaptation.refresh()  # at the apex
    law = adaptation.refit.current
    k, c, f0 = NEW_LAW
    np.testing.assert_allclose(law.gain, [[-k, -c]], rtol=1e-6)
    np.testing.assert_allclose(law.law_offset, [f0], rtol=1e-6, atol=1e-6)
    signals = ground_solution(controller)
    # the compiled QP now ties the ground force to the new law (the formula, independently)
    np.testing.assert_allclose(
        signals["Fg"], -k * signals["zg"] - c * signals["zdotg"] + f0, rtol=1e-6, atol=1e-6
    )
    assert controller.solver.compiled.A.nnz == compiled
    report = adaptation.report()
    assert report["model_updates"] >= 1 and report["spring_damper"]["stiffness"] == pytest.approx(k)


def test_a_dead_force_sensor_over_a_contact_leaves_the_model_in_use(
    models: FittedModels, reference: SampledHop
) -> None:
    controller = make_controller("sd-mpc", ROBOT, SIM, reference, models, DapcConfig())
    config = AdaptationConfig(forgetting=0.9)
    adaptation = GroundAdaptation(controller, models.trajectories, config)
    for _ in range(8):
        for state in contact_states(NEW_LAW):
            adaptation.add_sample(state)
        adaptation.refresh()
    rejected = adaptation.report().get("rejected_samples", 0)
    for state in contact_states(NEW_LAW, dead=True):
        adaptation.add_sample(state)
    adaptation.refresh()  # must not learn the fault
    # the gate turns down every dead reading but the few at the contact's ends, where the
    # true force is within the gate of zero
    assert adaptation.report()["rejected_samples"] - rejected >= 27
    law = adaptation.refit.current
    k, c, _ = NEW_LAW
    np.testing.assert_allclose(law.gain, [[-k, -c]], rtol=1e-2)
    signals = ground_solution(controller)  # the QP holds the law in use
    gain, offset = law.gain[0], law.law_offset[0]
    np.testing.assert_allclose(
        signals["Fg"],
        gain[0] * signals["zg"] + gain[1] * signals["zdotg"] + offset,
        rtol=1e-6,
        atol=1e-6,
    )


def test_a_lasting_sensor_fault_in_the_loop_is_kept_out_and_the_robot_hops_on(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arguments = ["pogox", "run", "--controller", "sd-mpc", "--reference", "recorded"]
    arguments += ["--data", str(mattress_folder), "--out", str(tmp_path), "--cycles", "4"]
    arguments += ["--json", "--adapt", "--adapt-max-residual", "15", "--force-fault-at", "1.0"]
    assert main(arguments) == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    adaptation = report["adaptation"]
    assert not report["fell"] and report["fallbacks"] == 0
    assert report["force_fault"] == {"at_s": 1.0, "gain": 0.0}
    # three contacts of dead readings, every one rejected; no refresh learns them
    assert adaptation["rejected_samples"] >= 60
    assert adaptation["refreshes"] >= 3
    rejected_refreshes = sum(
        count
        for key, count in adaptation.items()
        if key.startswith("refresh_") and key not in ("refresh_accepted", "refresh_ms")
    )
    assert rejected_refreshes >= 1  # refreshes turned down, and the loop went on
    prior = SpringDamperModel.fit(
        fit_models(load_dataset(mattress_folder), DapcConfig(), 1000, 1.0, 1e4).trajectories
    )
    assert adaptation["spring_damper"]["stiffness"] == pytest.approx(prior.stiffness, rel=0.1)
    assert len(report["height_rmse_by_cycle_m"]) == 4


def test_plan_force_change_is_the_relative_change_of_the_plans_ground_forces() -> None:
    plan = small_plan()
    ground = plan.ground
    d, v = plan.z[ground] - plan.z_nominal, plan.zdot[ground]
    n = d.size
    old, new = SpringDamperModel(600.0, 2.0, -1.0), SpringDamperModel(800.0, 1.0, 0.5)

    def matrices(model: SpringDamperModel) -> tuple[np.ndarray, np.ndarray]:
        sd = SpringDamperGround(model)
        return sd.force_matrix(n), np.full(n, model.offset)

    f_old, f_new = old.force(np.column_stack([d, v])), new.force(np.column_stack([d, v]))
    expected = np.linalg.norm(f_new - f_old) / np.linalg.norm(f_old)
    assert plan_force_change(matrices(old), matrices(new), plan) == pytest.approx(expected)
    assert plan_force_change(matrices(old), matrices(old), plan) == 0.0


def small_plan() -> HopPlan:
    """A DAMP-style plan on a spring-damper law with a short ground phase (fast)."""
    request = ReplanRequest(
        SpringDamperGround(SpringDamperModel(600.0, 2.0, -1.0)),
        HopSettings(period_bounds=(0.3, 1.5)),
        1.3,
        (10, 12),
    )
    return replan(request)


def test_a_background_replan_is_the_plan_planned_here_and_swaps_in_at_an_apex() -> None:
    ground = SpringDamperGround(SpringDamperModel(600.0, 2.0, -1.0))
    settings = HopSettings(period_bounds=(0.3, 1.5))
    contact = np.tile(np.r_[np.ones(12), np.zeros(30)], 6)  # contacts of 12 samples: N2 <= 12
    replanner = BackgroundReplanner(settings, 1.3, wait=True)
    try:
        assert replanner.take() is None
        assert replanner.request(ground, contact)
        assert not replanner.request(ground, contact)  # one at a time
        taken = replanner.take()
    finally:
        replanner.close()
    here = replan(ReplanRequest(ground, settings, 1.3, (10, 12)))
    assert isinstance(taken, PlannedHop)
    np.testing.assert_array_equal(taken.plan.u, here.u)
    assert taken.plan.n_ground == here.n_ground <= 12
    assert replanner.report() == {"replan_requests": 1, "replans": 1, "replan_failures": 0}
    clock = HopClock(1.0, 0.3, 0.9, SIM.dt)
    clock.reset(0.99, False)
    clock.touchdowns = 4
    clock.retime(taken)
    assert (clock.period, clock.touchdown_time, clock.time) == (
        taken.period,
        taken.touchdown_time,
        0.0,
    )
    assert clock.touchdowns == 4


def test_the_plans_model_is_outdated_once_the_held_contacts_fail_its_gate(
    models: FittedModels, reference: SampledHop
) -> None:
    """Contacts the plan's law predicts keep it; a stiffer terrain's fail its residual gate."""
    controller = make_controller("sd-mpc", ROBOT, SIM, reference, models, DapcConfig())
    adaptation = GroundAdaptation(controller, models.trajectories, AdaptationConfig(forgetting=0.9))
    assert not adaptation.plan_model_outdated()  # nothing held yet
    law = adaptation.refit.current
    own = (-float(law.gain[0, 0]), -float(law.gain[0, 1]), float(law.law_offset[0]))
    for _ in range(3):
        for state in contact_states(own):
            adaptation.add_sample(state)
        adaptation.refresh()
    assert not adaptation.plan_model_outdated()
    for _ in range(3):
        for state in contact_states(NEW_LAW):
            adaptation.add_sample(state)
        adaptation.refresh()
    assert adaptation.plan_model_outdated()
    # independently: the plan's law misses the stiffer contacts by more than the gate allows
    k, c, f0 = NEW_LAW
    phase = np.linspace(0.0, np.pi, 30)
    d, v = -0.1 * np.sin(phase), -0.1 * np.pi / 0.15 * np.cos(phase)
    miss = (-k * d - c * v + f0) - (-own[0] * d - own[1] * v + own[2])
    assert np.sqrt(np.mean(miss**2)) > adaptation.refit.gate * adaptation.refit.fit_error
