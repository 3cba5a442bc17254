"""Online adaptation of the MPCs' ground models: guarded refits from the estimated contacts.

Every step's estimate (:class:`~problems.pogox.types.EstimatedState`) gives a
sample of the interaction: the deformation ``z - z_nominal``, its rate
``zdot`` and the leg force ``F`` in contact, as in the training data
(:mod:`problems.pogox.data.interaction`). A
:class:`~hybrid_deepc.predictors.adaptation.GuardedRefit` of the controller's
ground predictor takes them as they come: the data transition matrix (DAPC)
each contact as one piece padded with the zeros of the flight around it (the
Hankel columns that touch the contact; the columns of flight only are zero and
add nothing to the sums), the spring-damper law with offset (sd-mpc: the
recursive least squares of ``k, c, F0`` with forgetting, from the same Gram
sums) the contact samples only. The residual gate, the held-out test and the
conditioning guard are the refit's.

The refit is refreshed at each apex (default: between hops, the real-time step
untouched) or after every contact sample (``per_sample``, its cost in the
run's ``adaptation.sample_ms``). An accepted refit reaches the compiled QP
without recompiling (:meth:`~hybrid_deepc.control.MPCSolver.update_predictor`);
a rejected one leaves the model in use.

Re-planning (``replan``): after an accepted refit, when the plan's model
fails the residual gate on the held contacts (:meth:`GroundAdaptation.plan_model_outdated`:
the re-plan starts with the first trustworthy model after a terrain change)
or the model in use predicts, along the tracked plan's ground phase, forces
that differ from those of the model the plan was made with by more than
``replan_threshold`` (relative RMS,
:func:`~problems.pogox.control.replan.plan_force_change`), DAMP re-plans in the
background on the adapted model (:class:`~problems.pogox.control.replan.BackgroundReplanner`):
for sd-mpc the adapted law, for DAPC the data transition matrix of the
training data followed by the recent samples, with the refit's forgetting. The
new plan is swapped in at an apex.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from hybrid_deepc.data import Trajectory
from hybrid_deepc.errors import HybridDeepcError
from hybrid_deepc.predictors import AffinePredictor, StaticLaw
from hybrid_deepc.predictors.adaptation import GuardedRefit, Refittable
from problems.pogox.control.dapc import HybridMPCController
from problems.pogox.control.reference import PlannedHop
from problems.pogox.control.replan import BackgroundReplanner, plan_force_change
from problems.pogox.ground.data_augmented import DataAugmentedGround
from problems.pogox.ground.model import GroundModel
from problems.pogox.ground.spring_damper import SpringDamperGround, SpringDamperModel
from problems.pogox.types import EstimatedState, PogoXError, TrackedHop

#: Default forgetting factors per refit column: the data transition matrix has a
#: column per sample of a contact and its surrounding flight (about 80 a hop),
#: the law one per contact sample (about 30 a hop); both forget over about a hop.
DEFAULT_FORGETTING = {"dapc": 0.99, "sd-mpc": 0.97}

#: The refit's held set (columns) by controller: about one contact's columns.
DEFAULT_HELD = {"dapc": 75, "sd-mpc": 25}

#: The residual gate's memory (columns) by controller: more than two contacts' columns,
#: so that a lasting change opens the gate after more than a contact and a fault over
#: one contact stays out.
DEFAULT_GATE_MEMORY = {"dapc": 200, "sd-mpc": 80}

#: Recent samples kept for a DAPC re-plan (about 9 hops).
REPLAN_SAMPLES = 2000


@dataclass(frozen=True)
class AdaptationConfig:
    """How the ground model adapts.

    Attributes
    ----------
    window : int, optional
        Refit on the last ``window`` accepted columns only.
    forgetting : float, optional
        Forgetting factor per column (default :data:`DEFAULT_FORGETTING`, unless ``window``).
    per_sample : bool
        Refresh after every contact sample instead of at each apex.
    gate : float
        The refit's residual gate factor.
    max_residual : float, optional
        Absolute bound (N) on a column's RMS prediction error.
    min_rcond : float, optional
        Least reciprocal condition number of a refit's normal matrix; default:
        a tenth of the starting model's (the data transition matrix of the
        training data has about 5e-11 on the mattress).
    replan : bool
        Re-plan after an accepted refit when the model has moved by more than
        ``replan_threshold`` or the plan's model is outdated
        (:meth:`GroundAdaptation.plan_model_outdated`).
    replan_threshold : float
        Relative RMS change of the plan's ground forces that triggers a re-plan.
    replan_wait : bool
        Take a re-plan at the apex after its request, waiting for it (reproducible runs).
    """

    window: int | None = None
    forgetting: float | None = None
    per_sample: bool = False
    gate: float = 5.0
    max_residual: float | None = None
    min_rcond: float | None = None
    replan: bool = False
    replan_threshold: float = 0.1
    replan_wait: bool = True


def prior_law(
    ground: SpringDamperGround, trajectories: list[Trajectory], horizon: int
) -> StaticLaw:
    """sd-mpc's law as a least-squares fit on the contact samples it was fitted on (its Gram sums).

    The law is the one the controller declared (:meth:`SpringDamperGround.law`)
    to rounding, with a fitted offset unless the law has none (the
    ``zero-offset`` fit); the sums let the refit start from the training data.
    """
    u = np.vstack([t.u for t in trajectories])
    y = np.vstack([t.y for t in trajectories])
    contact = np.any(u != 0.0, axis=1)
    return StaticLaw.fit(u[contact], y[contact], horizon, fit_offset=ground.model.offset != 0.0)


class GroundAdaptation:
    """The :class:`~problems.pogox.types.Adaptation` of a hybrid MPC's ground model.

    Parameters
    ----------
    controller : HybridMPCController
        The MPC whose ``ground`` block adapts.
    trajectories : list of Trajectory
        The interaction data its model was fitted on.
    config : AdaptationConfig
    replanner : BackgroundReplanner, optional
        Needed with ``config.replan``.
    """

    def __init__(
        self,
        controller: HybridMPCController,
        trajectories: list[Trajectory],
        config: AdaptationConfig,
        replanner: BackgroundReplanner | None = None,
    ) -> None:
        if config.replan and replanner is None:
            raise PogoXError("re-planning needs a BackgroundReplanner")
        self.controller, self.config, self.replanner = controller, config, replanner
        self.trajectories = trajectories
        ground, horizon = controller.ground, controller.config.horizon
        predictor: AffinePredictor
        if isinstance(ground, SpringDamperGround):
            predictor = prior_law(ground, trajectories, horizon)
        elif isinstance(ground, DataAugmentedGround):
            predictor = ground.predictor(horizon)
        else:
            raise PogoXError(f"no online adaptation for the {ground.name} ground model")
        forgetting = config.forgetting
        if forgetting is None:
            forgetting = 1.0 if config.window else DEFAULT_FORGETTING[controller.name]
        self.forgetting = forgetting
        min_rcond = config.min_rcond
        if min_rcond is None:
            gram, count = predictor.prior_gram()
            if gram is None:
                raise PogoXError(f"the {ground.name} ground model keeps no Gram sums to adapt from")
            min_rcond = 0.1 * predictor.from_gram(gram, count)[1]
        self.min_rcond = min_rcond
        self.refit = GuardedRefit(
            predictor,
            min_rcond=min_rcond,
            window=config.window,
            forgetting=forgetting,
            gate=config.gate,
            gate_memory=DEFAULT_GATE_MEMORY[controller.name],
            max_residual=config.max_residual,
            held=DEFAULT_HELD[controller.name],
        )
        self._padding = predictor.layout.depth - 1 if predictor.layout.t_ini else 0
        self._zeros = (np.zeros((self._padding, 2)), np.zeros((self._padding, 1)))
        self._in_contact = False
        self._plan_model = self._forces(predictor)
        self._plan_predictor: Refittable = self.refit.predictor  # the model the plan was made with
        self._recent: deque[tuple[float, float, float, int]] = deque(maxlen=REPLAN_SAMPLES)
        self._new_reference: TrackedHop | None = None
        self.refreshes = 0
        self.updates = 0
        self.update_failures = 0

    # -- samples ----------------------------------------------------------------------------

    def add_sample(self, state: EstimatedState) -> None:
        """Take one estimate: a contact sample into the refit (refreshed at once if per-sample)."""
        contact = bool(state.contact)
        deformation = state.z - self.controller.robot.z_nominal
        gate = 1.0 if contact else 0.0
        self._recent.append((gate * deformation, gate * state.zdot, gate * state.force, contact))
        if not all(np.isfinite((deformation, state.zdot, state.force))):
            return  # never into the sums; the refit would refuse the piece
        if contact and not self._in_contact and self._padding:
            self.refit.add(*self._zeros, continues=False)  # the flight before touchdown
        if not contact and self._in_contact and self._padding:
            self.refit.add(*self._zeros, continues=True)  # and after liftoff
        self._in_contact = contact
        if contact:
            self.refit.add([[deformation, state.zdot]], [[state.force]], continues=True)
            if self.config.per_sample:
                self.refresh()

    # -- refresh ----------------------------------------------------------------------------

    def refresh(self) -> None:
        """Refresh the refit; an accepted model goes to the MPC (and may trigger a re-plan)."""
        if self._in_contact and not self.config.per_sample:
            return  # mid-contact (an apex is in flight; nothing to do)
        result = self.refit.refresh()
        self.refreshes += 1
        if not result.accepted:
            return
        try:
            self.controller.solver.update_predictor("ground", result.predictor)
        except HybridDeepcError:  # a predictor the QP cannot take: the model in use stays
            self.update_failures += 1
            return
        self.updates += 1
        if self.config.replan and not self.config.per_sample:
            self._maybe_replan(result.predictor)

    def _forces(self, predictor: AffinePredictor) -> tuple[np.ndarray, np.ndarray]:
        return predictor.G_future, predictor.offset

    def _maybe_replan(self, predictor: AffinePredictor) -> None:
        reference = self.controller.reference
        assert self.replanner is not None
        if not isinstance(reference, PlannedHop) or self.replanner.busy:
            return
        model = self._forces(predictor)
        moved = (
            plan_force_change(self._plan_model, model, reference.plan)
            > self.config.replan_threshold
        )
        if not (moved or self.plan_model_outdated()):
            return
        recent = np.array(self._recent)
        if self.replanner.request(self._replan_ground(predictor, recent), recent[:, 3]):
            self._plan_model, self._plan_predictor = model, self.refit.predictor

    def plan_model_outdated(self) -> bool:
        """Whether the plan's model fails the residual gate on the held contacts as a whole.

        Its RMS error on the refit's held samples (the latest accepted
        contacts) above ``gate`` times the starting fit's own error
        (:attr:`GuardedRefit.fit_error
        <hybrid_deepc.predictors.adaptation.GuardedRefit.fit_error>`): the
        terrain the plan was made for is gone. Asked after a refit the
        guards accepted (a model that predicts those contacts better), so
        the re-plan starts with the first trustworthy model after a change,
        however little it has moved yet, and again while the plan's model
        stays outdated.
        """
        error = self.refit.held_error(self._plan_predictor)
        return bool(error > self.refit.gate * self.refit.fit_error)

    def _replan_ground(self, predictor: AffinePredictor, recent: np.ndarray) -> GroundModel:
        """The ground model a re-plan uses: the adapted law, or the DTM on old then new data."""
        if isinstance(predictor, StaticLaw):
            gain, offset = predictor.gain[0], float(predictor.law_offset[0])
            return SpringDamperGround(SpringDamperModel(-gain[0], -gain[1], offset))
        ground = self.controller.ground
        assert isinstance(ground, DataAugmentedGround)
        samples = Trajectory(recent[:, :2], recent[:, 2:3], self.controller.sim.dt)
        return DataAugmentedGround(
            [*self.trajectories, samples],
            ground.t_ini,
            ground.lambda_g,
            ground.lambda_y,
            forgetting=self.forgetting,
        )

    def new_reference(self) -> TrackedHop | None:
        """A finished re-plan (given to the controller now), at an apex; else None."""
        if self.replanner is None:
            return None
        plan = self.replanner.take()
        if plan is not None:
            self.controller.reference = plan
        return plan

    def close(self) -> None:
        """Stop the re-planner's process, if any."""
        if self.replanner is not None:
            self.replanner.close()

    def report(self) -> dict[str, object]:
        """Counts: samples accepted and rejected by the gate, refreshes by outcome, updates."""
        counts = {key.replace(" ", "_"): value for key, value in sorted(self.refit.counts.items())}
        report: dict[str, object] = {
            "mode": "per-sample" if self.config.per_sample else "apex",
            "forgetting": self.forgetting if self.config.window is None else None,
            "window": self.config.window,
            "min_rcond": self.min_rcond,
            "refreshes": self.refreshes,
            "model_updates": self.updates,
            "update_failures": self.update_failures,
        }
        report.update(counts)
        current = self.refit.current
        if isinstance(current, StaticLaw):
            (stiffness, damping), offset = -current.gain[0], float(current.law_offset[0])
            law = {"stiffness": float(stiffness), "damping": float(damping), "offset": offset}
            report["spring_damper"] = law
        if self.replanner is not None:
            report |= self.replanner.report()
            report["plan_period_s"] = self.controller.reference.period
        return report
