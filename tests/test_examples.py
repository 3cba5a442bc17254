"""The scripts in examples/ run and reach what their docstrings say they print."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))


def run_example(name: str, tmp_path: Path) -> str:
    result = subprocess.run(
        [sys.executable, str(ROOT / "examples" / name)],
        cwd=tmp_path,  # nothing may be written into the working tree
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_every_example_is_covered() -> None:
    names = {path.name for path in EXAMPLES}
    assert names == {
        "compliant_landing.py",
        "deepc_tracking.py",
        "lti_predictors.py",
        "soft_wall_press.py",
    }


def test_compliant_landing_agrees_across_backends(tmp_path: Path) -> None:
    out = run_example("compliant_landing.py", tmp_path)
    objectives = [float(v) for v in re.findall(r"solved, objective ([0-9.]+)", out)]
    assert len(objectives) == 4
    assert max(objectives) - min(objectives) <= 2e-3 * max(objectives)


def test_lti_predictors_predict_the_true_outputs(tmp_path: Path) -> None:
    out = run_example("lti_predictors.py", tmp_path)
    errors = [float(v) for v in re.findall(r"NRMSE ([0-9.e+-]+)", out)]
    assert len(errors) == 2
    assert max(errors) < 0.01


def test_deepc_reaches_the_set_point(tmp_path: Path) -> None:
    out = run_example("deepc_tracking.py", tmp_path)
    error = float(re.search(r"error ([0-9.e+-]+)", out).group(1))
    assert error < 1e-3


def test_soft_wall_press_holds_the_target_force(tmp_path: Path) -> None:
    out = run_example("soft_wall_press.py", tmp_path)
    assert "pad model: largest 20-step prediction error" in out
    mean, deviation = re.search(
        r"force ([0-9.]+) N \(target 3.0 N, largest deviation ([0-9.]+) N\)", out
    ).groups()
    assert abs(float(mean) - 3.0) < 0.1
    assert float(deviation) < 0.2
    peak = float(re.search(r"peak ([0-9.]+) N", out).group(1))
    assert peak < 5.0  # the approach speed limit keeps the impact soft


@pytest.mark.parametrize("path", EXAMPLES, ids=lambda path: path.name)
def test_example_has_a_docstring_saying_how_to_run_it(path: Path) -> None:
    assert f"python examples/{path.name}" in path.read_text()
