"""The scripts in examples/ run and reach what their docstrings say they print."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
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


@pytest.fixture(scope="module")
def soft_wall_output(tmp_path_factory: pytest.TempPathFactory) -> str:
    return run_example("soft_wall_press.py", tmp_path_factory.mktemp("soft_wall"))


NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?")


def quoted_output(rst: str) -> list[str]:
    """The lines of the literal blocks (a paragraph ending in ``::``) of a page."""
    lines, quoted, inside = rst.splitlines(), [], False
    for index, line in enumerate(lines):
        if inside:
            if line.strip() and not line.startswith(" "):
                inside = False
            elif line.strip():
                quoted.append(line.strip())
        if line.rstrip().endswith("::") and not line.lstrip().startswith(".."):
            inside = index + 1 < len(lines) and not lines[index + 1].strip()
    return quoted


def test_every_example_is_covered() -> None:
    names = {path.name for path in EXAMPLES}
    assert names == {
        "compliant_landing.py",
        "deepc_tracking.py",
        "finger_press_hold.py",
        "lti_predictors.py",
        "soft_wall_press.py",
    }


def test_compliant_landing_agrees_across_backends(tmp_path: Path) -> None:
    out = run_example("compliant_landing.py", tmp_path)
    objectives = [float(v) for v in re.findall(r"solved, objective ([0-9.]+)", out)]
    assert len(objectives) == 4
    assert max(objectives) - min(objectives) <= 2e-3 * max(objectives)


def test_finger_press_hold_agrees_on_every_backend_and_form(tmp_path: Path) -> None:
    out = run_example("finger_press_hold.py", tmp_path)
    rows = re.findall(r"(\w+) (sparse|condensed) +(\w+) +objective (\S+)", out)
    assert sorted((name, form) for name, form, _, _ in rows) == sorted(
        (name, form)
        for name in ("osqp", "clarabel", "piqp", "daqp")
        for form in ("sparse", "condensed")
    )
    assert all(status == "solved" for _, _, status, _ in rows), out
    objectives = [float(value) for _, _, _, value in rows]
    assert max(objectives) - min(objectives) <= 1e-6 * min(objectives)
    low, high = (float(v) for v in re.search(r"hold force (\S+) \.\. (\S+) N", out).groups())
    assert 1.8 - 1e-6 <= low <= high <= 2.2 + 1e-6  # the hold band


def test_lti_predictors_predict_the_true_outputs(tmp_path: Path) -> None:
    out = run_example("lti_predictors.py", tmp_path)
    errors = [float(v) for v in re.findall(r"NRMSE ([0-9.e+-]+)", out)]
    assert len(errors) == 2
    assert max(errors) < 0.01


def test_deepc_reaches_the_set_point(tmp_path: Path) -> None:
    out = run_example("deepc_tracking.py", tmp_path)
    error = float(re.search(r"error ([0-9.e+-]+)", out).group(1))
    assert error < 1e-3


def test_soft_wall_press_holds_the_target_force(soft_wall_output: str) -> None:
    out = soft_wall_output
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


def test_tutorial_quotes_what_the_script_prints(soft_wall_output: str) -> None:
    printed = [line.strip() for line in soft_wall_output.splitlines()]
    quoted = quoted_output((ROOT / "docs" / "tutorial.rst").read_text())
    assert len(quoted) >= 8
    for line in quoted:
        words = NUMBER.sub("#", line).split()
        same_words = [out for out in printed if NUMBER.sub("#", out).split() == words]
        assert same_words, f"the tutorial quotes a line the script does not print: {line}"
        numbers = [float(value) for value in NUMBER.findall(line)]
        assert any(
            np.allclose([float(v) for v in NUMBER.findall(out)], numbers, rtol=0.1, atol=0.0)
            for out in same_words
        ), f"the tutorial quotes {line!r}, the script prints {same_words}"
    qp_line = next(line for line in printed if line.startswith("QP:"))
    assert f"``{qp_line}``" in (ROOT / "docs" / "tutorial.rst").read_text()
