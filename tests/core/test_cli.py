"""The hybrid-deepc command and the predictor demo."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from hybrid_deepc.cli import main


@pytest.mark.core
def test_help_lists_subcommands(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--help"])
    assert exit_info.value.code == 0
    assert "lti-demo" in capsys.readouterr().out


def test_lti_demo_predicts_accurately(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status = main(["lti-demo", "--samples", "600", "--out", str(tmp_path), "--json"])
    assert status == 0
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert set(summary["nrmse"]) == {"data transition matrix", "least squares (SPC)"}
    assert all(value < 0.02 for value in summary["nrmse"].values())
    assert (tmp_path / "lti_predictions.png").stat().st_size > 0


def test_library_errors_become_one_line_messages(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    status = main(["lti-demo", "--samples", "30", "--out", str(tmp_path)])
    assert status == 2
    assert "not persistently exciting" in capsys.readouterr().err


@pytest.mark.core
def test_percentiles_summarise_durations_in_their_own_unit() -> None:
    import numpy as np
    import pytest

    from hybrid_deepc.timing import percentiles

    summary = percentiles(np.arange(1.0, 101.0))  # 1 .. 100
    assert summary == {"p50": 50.5, "p95": pytest.approx(95.05), "max": 100.0}
    assert percentiles([3.0]) == {"p50": 3.0, "p95": 3.0, "max": 3.0}
    with pytest.raises(ValueError, match="no durations"):
        percentiles([])
