"""The outer search over the ground-phase length ``N2`` (thesis eq. 3.6).

``J(N2)`` (the optimal cost of the hop NLP for ``N2`` ground samples) is a
non-smooth function of an integer, expensive to evaluate (a predictor fit
and an NLP solve). :func:`bayesian_search` minimises it with the Gaussian
process of the ``bayesian-optimization`` package (``bayes_opt``: Matern 5/2
kernel, hyperparameters refitted by maximum likelihood after every
evaluation, an integer parameter) and its expected-improvement
acquisition:

* the search starts from ``initial`` evenly spaced values of the range
  (a deterministic design: in one dimension it covers the range better
  than random draws), then asks the library for the next ``N2``;
* the GP models ``-log J`` (costs span orders of magnitude); an infeasible
  ``N2`` (no plan) is scored as the cost bound ``J_max`` the caller gives;
* a suggestion that was already evaluated (the library rounds a
  continuous optimum to an integer) is replaced by the unevaluated ``N2``
  with the largest expected improvement under the same GP;
* the library's random state is seeded: the search is reproducible.

:func:`exhaustive_search` evaluates every ``N2`` of the range, the
reference that the BO is checked against.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import numpy as np
from tqdm import tqdm

from problems.pogox.types import PogoXError

if TYPE_CHECKING:
    from bayes_opt import BayesianOptimization


@dataclass(frozen=True)
class Evaluation:
    """One evaluation of ``J(N2)``.

    Attributes
    ----------
    n2 : int
    cost : float
        ``J(N2)`` (N^2), ``inf`` when the NLP has no solution.
    seconds : float
        Wall-clock time of the evaluation (s).
    """

    n2: int
    cost: float
    seconds: float

    @property
    def feasible(self) -> bool:
        """Whether a plan was found."""
        return math.isfinite(self.cost)


@dataclass(frozen=True)
class SearchResult:
    """The evaluations of a search, in order.

    Attributes
    ----------
    evaluations : tuple of Evaluation
        One per distinct ``N2`` evaluated.
    seconds : float
        Wall-clock time of the whole search (s).
    """

    evaluations: tuple[Evaluation, ...]
    seconds: float

    @property
    def best(self) -> Evaluation:
        """The feasible evaluation of least cost (the first of equals).

        Raises
        ------
        PogoXError
            If no evaluated ``N2`` had a plan.
        """
        feasible = [e for e in self.evaluations if e.feasible]
        if not feasible:
            tried = ", ".join(str(e.n2) for e in self.evaluations)
            raise PogoXError(f"no N2 of those evaluated ({tried}) gives a feasible hop")
        return min(feasible, key=lambda e: e.cost)


def parse_n2_range(text: str) -> tuple[int, int]:
    """Parse ``LOW:HIGH`` (inclusive integers) and check it is a non-empty range of N2 >= 2.

    Raises
    ------
    PogoXError
        On malformed text, ``LOW < 2`` or an empty range (``LOW > HIGH``).
    """
    low, sep, high = text.partition(":")
    try:
        bounds = (int(low), int(high if sep else low))
    except ValueError as error:
        raise PogoXError(f"N2 range must be LOW:HIGH integers, got {text!r}") from error
    check_n2_range(*bounds)
    return bounds


def check_n2_range(low: int, high: int) -> None:
    """Raise :class:`PogoXError` unless ``2 <= low <= high``."""
    if low > high:
        raise PogoXError(f"empty N2 range {low}:{high} (LOW must not exceed HIGH)")
    if low < 2:
        raise PogoXError(f"N2 range {low}:{high} must start at 2 ground samples or more")


def _score(cost: float, bound: float) -> float:
    """GP target: ``-log J``, infeasible scored at the bound."""
    return -math.log(min(cost, bound))


def bayesian_search(
    cost: Callable[[int], float],
    low: int,
    high: int,
    budget: int,
    bound: Callable[[int], float],
    initial: int = 4,
    seed: int = 0,
    progress: bool = True,
    label: str = "",
) -> SearchResult:
    """Minimise ``cost(N2)`` over the integers ``low..high`` with Bayesian optimisation.

    Parameters
    ----------
    cost : callable
        ``J(N2)`` (N^2), ``inf`` for an infeasible ``N2``.
    low, high : int
        Inclusive range of ``N2``.
    budget : int
        Number of distinct ``N2`` to evaluate (at most the range size).
    bound : callable
        ``J_max(N2)``, a cost no plan exceeds; infeasible ``N2`` are scored
        as this bound.
    initial : int
        Size of the evenly spaced initial design (at least 2).
    seed : int
        Seed of the library's random state.
    progress : bool
        Show a progress bar over the evaluations.
    label : str
        Shown in the progress bar.

    Returns
    -------
    SearchResult
    """
    # imported here: a run that reads a cached plan (a sweep's cell) never needs it, and it
    # pulls in scikit-learn (about half of the command's import time)
    from bayes_opt import BayesianOptimization, acquisition

    check_n2_range(low, high)
    size = high - low + 1
    budget = min(budget, size)
    initial = min(max(initial, 2), budget)
    with warnings.catch_warnings():
        # bayes_opt 3.x flags integer parameters as experimental; they are what N2 is
        warnings.filterwarnings("ignore", message="Non-float parameters are experimental")
        optimizer = BayesianOptimization(
            f=None,
            pbounds={"n2": (low, high, int)},
            acquisition_function=acquisition.ExpectedImprovement(xi=0.01),
            random_state=seed,
            verbose=0,
        )
    design = np.unique(np.round(np.linspace(low, high, initial)).astype(int))
    evaluations: list[Evaluation] = []
    start = time.perf_counter()
    description = f"BO over N2 {label}".rstrip()
    with tqdm(total=budget, desc=description, unit="NLP", disable=not progress) as bar:
        while len(evaluations) < budget:
            done = {e.n2 for e in evaluations}
            if len(evaluations) < design.size:
                n2 = int(design[len(evaluations)])
            else:
                n2 = round(float(optimizer.suggest()["n2"]))
                if n2 in done:
                    n2 = _best_unevaluated(optimizer, low, high, done)
            tic = time.perf_counter()
            value = float(cost(n2))
            evaluations.append(Evaluation(n2, value, time.perf_counter() - tic))
            optimizer.register(params={"n2": n2}, target=_score(value, bound(n2)))
            best = min(e.cost for e in evaluations)
            bar.set_postfix(n2=n2, cost=f"{value:.4g}", best=f"{best:.4g}")
            bar.update()
    return SearchResult(tuple(evaluations), time.perf_counter() - start)


def _best_unevaluated(optimizer: BayesianOptimization, low: int, high: int, done: set[int]) -> int:
    """The unevaluated ``N2`` of largest expected improvement under the optimizer's GP."""
    from bayes_opt import acquisition  # imported by the search that calls this

    candidates = [n2 for n2 in range(low, high + 1) if n2 not in done]
    # bayes_opt annotates predict without overloads; with return_std it returns (mean, std)
    mean, std = cast(
        tuple[np.ndarray, np.ndarray],
        optimizer.predict([{"n2": n2} for n2 in candidates], return_std=True),
    )
    acq = optimizer.acquisition_function
    if not isinstance(acq, acquisition.ExpectedImprovement):
        raise TypeError(f"the N2 search needs expected improvement, not {type(acq).__name__}")
    acq.y_max = optimizer.space.target.max()
    improvement = acq.base_acq(mean, std)
    return candidates[int(np.argmax(improvement))]


def exhaustive_search(
    cost: Callable[[int], float], low: int, high: int, progress: bool = True, label: str = ""
) -> SearchResult:
    """Evaluate ``cost(N2)`` for every ``N2`` in ``low..high`` (the reference for the BO)."""
    check_n2_range(low, high)
    evaluations = []
    start = time.perf_counter()
    description = f"every N2 {label}".rstrip()
    for n2 in tqdm(range(low, high + 1), desc=description, unit="NLP", disable=not progress):
        tic = time.perf_counter()
        value = float(cost(n2))
        evaluations.append(Evaluation(n2, value, time.perf_counter() - tic))
    return SearchResult(tuple(evaluations), time.perf_counter() - start)
