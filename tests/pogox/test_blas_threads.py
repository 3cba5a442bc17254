"""A closed loop's results do not depend on the machine's BLAS thread count."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

#: What a run computes (its timings aside), compared bit for bit.
RESULTS = (
    "height_rmse_m",
    "height_rmse_stance_m",
    "height_rmse_flight_m",
    "velocity_rmse_mps",
    "apex_error_m",
    "touchdown_timing_error_s",
    "ground_force_prediction_rmse_n",
    "fallbacks",
    "fell",
)


def run_report(folder: Path, blas_threads: int) -> dict[str, object]:
    """``pogox run --json`` (DAPC, recorded hop, 1 cycle) in ``folder``, BLAS on so many threads.

    The run collects the default dataset in ``folder/runs`` if it is not there yet.
    """
    command = [sys.executable, "-m", "hybrid_deepc.cli", "pogox", "run", "--reference", "recorded"]
    command += ["--cycles", "1", "--json", "--out", f"out-{blas_threads}"]
    environment = os.environ | {"OPENBLAS_NUM_THREADS": str(blas_threads)}
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        env=environment,
        cwd=folder,
        timeout=600,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.integration  # two `pogox run` subprocesses on the default (50-cycle) dataset
def test_a_run_gives_the_same_results_on_one_and_on_two_blas_threads(tmp_path: Path) -> None:
    # with the ground models fitted on the default dataset, the results differed in
    # their last digits between one and two threads before BLAS was pinned
    one = run_report(tmp_path, 1)
    two = run_report(tmp_path, 2)
    assert {key: one[key] for key in RESULTS} == {key: two[key] for key in RESULTS}
