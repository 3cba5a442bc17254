"""The soak benchmark: its report against the run's own log. Times are never asserted."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main

pytestmark = pytest.mark.integration


def test_soak_reports_the_run_against_its_log(
    mattress_folder: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    arguments = ["bench-soak", "--cycles", "2", "--reference", "recorded", "--json"]
    status = main([*arguments, "--data", str(mattress_folder), "--out", str(tmp_path)])
    assert status == 0
    report = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert report == json.loads((tmp_path / "soak.json").read_text())
    # the log, read independently: one row per step, its step times in ms
    log = np.genfromtxt(tmp_path / "recorded_dapc_log.csv", delimiter=",", names=True, dtype=None)
    step_ms = np.asarray(log["step_ms"], dtype=float)
    assert report["steps"] == step_ms.size > 300  # two hops of about 1.08 s at 200 Hz
    tenth = step_ms.size // 10
    for key, part in (
        ("solve_ms", step_ms),
        ("step_ms_first_tenth", step_ms[:tenth]),
        ("step_ms_last_tenth", step_ms[-tenth:]),
    ):
        expected = dict(zip(("p50", "p99", "max"), np.percentile(part, [50, 99, 100]), strict=True))
        assert {name: report[key][name] for name in expected} == pytest.approx(expected, rel=1e-9)
    assert report["steps_over_period"] == int(np.count_nonzero(step_ms > 5.0))
    assert report["nonfinite_steps"] == 0 and report["fallbacks"] == 0 and not report["fell"]
    rss = report["rss_mb"]
    assert report["rss_growth_mb"] == rss["end"] - rss["start"] and rss["start"] > 0
    assert report["gc"]["collections"] >= 1  # an apex per hop, the first fall aside
    assert len(report["load_average"]["start"]) == len(report["load_average"]["end"]) == 3
    assert report["controller"] == "dapc" and report["cycles"] == 2
