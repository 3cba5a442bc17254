"""Data-driven predictors of a random LTI system, checked against its true outputs.

One noisy random-input experiment (2000 samples, output noise 0.01) of a
stable 4-state, 2-input, 2-output system fits the data transition matrix
(slacked PEM-MPC) and the least-squares (SPC) predictor; both then predict
every 20-step window of a held-out experiment from its measured 8-sample
history. The printed error is the RMSE against the noiseless outputs,
divided by their range (``hybrid-deepc lti-demo`` does the same with a plot).

Run it with ``python examples/lti_predictors.py``.
"""

import numpy as np

from hybrid_deepc import DataTransitionMatrix, LeastSquaresPredictor
from problems.lti.demo import nrmse, rolling_predictions
from problems.lti.system import DiscreteLTI

T_INI, HORIZON, NOISE = 8, 20, 0.01
rng = np.random.default_rng(0)
system = DiscreteLTI.random(n=4, m=2, p=2, seed=0)
train, _ = system.experiment(2000, rng, noise=NOISE)
test, test_clean = system.experiment(400, rng, noise=NOISE)

predictors = {
    "data transition matrix": DataTransitionMatrix.fit(
        train, T_INI, HORIZON, lambda_g=1.0, lambda_y=1e3
    ),
    "least squares (SPC)": LeastSquaresPredictor.fit(train, T_INI, HORIZON),
}
for name, predictor in predictors.items():
    predictions, starts = rolling_predictions(predictor, test.u, test.y)
    truth = np.stack([test_clean[k : k + HORIZON] for k in starts])
    print(f"{name:<24} NRMSE {nrmse(predictions, truth):.2e} ({predictor.method})")
