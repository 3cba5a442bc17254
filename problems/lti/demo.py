"""``hybrid-deepc lti-demo``: the data-driven predictors on a random LTI system.

Collects one noisy random-input experiment, fits the data transition matrix
and the least-squares predictor, rolls both along a held-out experiment and
reports the normalised RMSE against the true (noiseless) outputs, with a plot.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hybrid_deepc.io import atomic_write
from hybrid_deepc.predictors import DataTransitionMatrix, LeastSquaresPredictor, LinearPredictor
from problems.commands import LTI_DEMO
from problems.lti.system import DiscreteLTI


def rolling_predictions(
    predictor: LinearPredictor, u: np.ndarray, y: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Predict every horizon-long window of a trajectory from its measured history.

    Returns the predictions and the start index of each window, shapes
    ``(windows, horizon, p)`` and ``(windows,)``.
    """
    t_ini, horizon = predictor.t_ini, predictor.horizon
    starts = np.arange(t_ini, u.shape[0] - horizon + 1, horizon)
    predictions = np.stack(
        [predictor.predict(u[k - t_ini : k], y[k - t_ini : k], u[k : k + horizon]) for k in starts]
    )
    return predictions, starts


def nrmse(predicted: np.ndarray, actual: np.ndarray) -> float:
    """Root-mean-square error divided by the range of ``actual``."""
    return float(np.sqrt(np.mean((predicted - actual) ** 2)) / np.ptp(actual))


@dataclass(frozen=True)
class Evaluation:
    """The demo's results: its JSON summary and what its plot draws.

    Attributes
    ----------
    summary : dict
        The settings and each predictor's NRMSE (``"nrmse"``, by predictor name).
    clean : numpy.ndarray
        True outputs of the held-out experiment, shape ``(400, p)``.
    rolled : dict
        Predictor name to (predictions ``(windows, horizon, p)``, window starts
        ``(windows,)``, fit method).
    """

    summary: dict[str, Any]
    clean: np.ndarray
    rolled: dict[str, tuple[np.ndarray, np.ndarray, str]]


def evaluate(args: argparse.Namespace) -> Evaluation:
    """Fit both predictors on one noisy experiment and roll them along a held-out one."""
    rng = np.random.default_rng(args.seed)
    system = DiscreteLTI.random(n=4, m=2, p=2, seed=args.seed)
    train, _ = system.experiment(args.samples, rng, noise=args.noise)
    test, test_clean = system.experiment(400, rng, noise=args.noise)
    predictors = {
        "data transition matrix": DataTransitionMatrix.fit(
            train, args.t_ini, args.horizon, lambda_g=1.0, lambda_y=1e3
        ),
        "least squares (SPC)": LeastSquaresPredictor.fit(train, args.t_ini, args.horizon),
    }
    summary: dict[str, Any] = {"samples": args.samples, "noise": args.noise, "t_ini": args.t_ini}
    summary |= {"horizon": args.horizon, "nrmse": {}}
    rolled: dict[str, tuple[np.ndarray, np.ndarray, str]] = {}
    for name, predictor in predictors.items():
        predictions, starts = rolling_predictions(predictor, test.u, test.y)
        actual = np.stack([test_clean[k : k + args.horizon] for k in starts])
        summary["nrmse"][name] = nrmse(predictions, actual)
        rolled[name] = (predictions, starts, predictor.method)
    return Evaluation(summary, test_clean, rolled)


def sweep_cell(options: Sequence[str]) -> dict[str, object]:
    """One ``lti-demo`` cell of a sweep: the JSON summary of these options (no plot)."""
    parser = argparse.ArgumentParser(prog="hybrid-deepc lti-demo")
    register(parser.add_subparsers())
    return evaluate(parser.parse_args(["lti-demo", *options])).summary


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc lti-demo``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evaluation = evaluate(args)
    summary, test_clean = evaluation.summary, evaluation.clean
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure, grid = plt.subplots(test_clean.shape[1], 1, figsize=(9, 5), sharex=True, squeeze=False)
    axes = grid[:, 0]
    axes[0].set_title(f"Rolling {args.horizon}-step predictions, noise std {args.noise}")
    for channel, axis in enumerate(axes):
        axis.plot(test_clean[:, channel], color="k", lw=1.2, label="true output")
        axis.set_ylabel(f"y[{channel}]")
    print(f"{'predictor':<26} {'NRMSE':>10}  fit method")
    colors = ("tab:red", "tab:blue")
    for (name, (predictions, starts, method)), color in zip(
        evaluation.rolled.items(), colors, strict=True
    ):
        print(f"{name:<26} {summary['nrmse'][name]:>10.4f}  {method}")
        for channel, axis in enumerate(axes):
            for index, k in enumerate(starts):
                steps = np.arange(k, k + args.horizon)
                label = name if index == 0 else None
                axis.plot(steps, predictions[index, :, channel], color=color, lw=1, label=label)
    axes[-1].set_xlabel("sample")
    axes[0].legend(loc="upper right", fontsize=8)
    figure.tight_layout()
    figure.savefig(out / "lti_predictions.png", dpi=120)
    plt.close(figure)
    atomic_write(out / "lti_summary.json", json.dumps(summary, indent=2))
    print(f"plot: {out / 'lti_predictions.png'}  summary: {out / 'lti_summary.json'}")
    if args.json:
        print(json.dumps(summary))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``lti-demo`` subcommand."""
    parser = subparsers.add_parser("lti-demo", help=LTI_DEMO.help)
    parser.add_argument("--samples", type=int, default=2000, help="training samples")
    parser.add_argument("--noise", type=float, default=0.01, help="output noise std")
    parser.add_argument("--t-ini", type=int, default=8, help="history length (samples)")
    parser.add_argument("--horizon", type=int, default=20, help="prediction horizon (samples)")
    parser.add_argument("--seed", type=int, default=0, help="random seed")
    parser.add_argument("--out", default="runs/lti-demo", help="output folder")
    parser.add_argument("--json", action="store_true", help="also print the summary as JSON")
    parser.set_defaults(handler=run)
