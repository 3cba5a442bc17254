"""A sweep process killed at a random moment keeps its rows; the rerun runs only the rest."""

from __future__ import annotations

import json
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.sweep.store import ResultStore
from problems.lti.demo import sweep_cell
from tests.interrupt import interrupt_after

pytestmark = pytest.mark.integration

CELLS = 8
SWEEP = ["sweep", "--backend", "serial", "--no-progress", "--grid", "seed=0,1,2,3,4,5,6,7"]
COMMAND = ["--", "lti-demo", "--samples", "3000"]


@pytest.mark.parametrize("signal_number", [signal.SIGINT, signal.SIGKILL], ids=["INT", "KILL"])
def test_killed_sweep_keeps_its_rows_and_the_rerun_runs_only_the_missing_cells(
    tmp_path: Path, signal_number: int, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng()
    after = int(rng.integers(1, CELLS - 1))
    out = tmp_path / "out"
    arguments = [*SWEEP, "--out", str(out)]
    store = ResultStore(out)
    # The child is stopped at a random moment after its row `after`, then signalled.
    moment, returncode, stderr = interrupt_after(
        [sys.executable, "-m", "hybrid_deepc.cli", *arguments, "--force", *COMMAND],
        lambda: len(store.rows()),
        after,
        CELLS,
        signal_number,
        [float(rng.uniform(0.0, 0.3)), 0.05, 0.0, 0.0],
        lambda: [path.unlink() for path in store.rows_folder.glob("*.json")],
        "row",
    )
    expected_status = 130 if signal_number == signal.SIGINT else -signal.SIGKILL
    assert returncode == expected_status, (moment, stderr)
    kept = store.rows()
    assert after <= len(kept) < CELLS, moment
    assert main([*arguments, "--json", *COMMAND]) == 0
    captured = capsys.readouterr()
    assert f"{CELLS - len(kept)} cells run, {len(kept)} finished before" in captured.err
    rows = json.loads(captured.out)
    assert [row["seed"] for row in rows] == list(range(CELLS))
    for row in rows:
        if row["cell"] in kept:
            assert row == kept[row["cell"]], moment  # not run again
        expected = sweep_cell(["--samples", "3000", "--seed", str(row["seed"])])
        assert row["nrmse.data transition matrix"] == expected["nrmse"]["data transition matrix"]
    assert main([*arguments, *COMMAND]) == 0
    assert f"0 cells run, {CELLS} finished before" in capsys.readouterr().err
