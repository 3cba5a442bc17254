"""``hybrid-deepc lti-demo``: the data-driven predictors on a random LTI system.

Collects one noisy random-input experiment, fits the data transition matrix
and the least-squares predictor, rolls both along a held-out experiment and
reports the normalised RMSE against the true (noiseless) outputs, with a plot.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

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


def run(args: argparse.Namespace) -> int:
    """Handler of ``hybrid-deepc lti-demo``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    figure, axes = plt.subplots(system.p, 1, figsize=(9, 5), sharex=True)
    axes[0].set_title(f"Rolling {args.horizon}-step predictions, noise std {args.noise}")
    for channel, axis in enumerate(axes):
        axis.plot(test_clean[:, channel], color="k", lw=1.2, label="true output")
        axis.set_ylabel(f"y[{channel}]")
    summary = {"samples": args.samples, "noise": args.noise, "t_ini": args.t_ini}
    summary |= {"horizon": args.horizon, "nrmse": {}}
    print(f"{'predictor':<26} {'NRMSE':>10}  fit method")
    for (name, predictor), color in zip(predictors.items(), ("tab:red", "tab:blue"), strict=True):
        predictions, starts = rolling_predictions(predictor, test.u, test.y)
        actual = np.stack([test_clean[k : k + args.horizon] for k in starts])
        error = nrmse(predictions, actual)
        summary["nrmse"][name] = error
        print(f"{name:<26} {error:>10.4f}  {predictor.method}")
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
