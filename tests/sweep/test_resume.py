"""A sweep process killed at a random moment keeps its rows; the rerun runs only the rest."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.sweep.store import ResultStore
from problems.lti.demo import sweep_cell
from tests.pogox.test_storage import default_interrupt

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
    # The child is stopped (SIGSTOP) at a random moment after its row `after`, then
    # signalled; an attempt in which every row was already written is tried again.
    for attempt, delay in enumerate([float(rng.uniform(0.0, 0.3)), 0.05, 0.0, 0.0]):
        moment = f"signalled {delay:.3f} s after row {after} (attempt {attempt + 1})"
        process = subprocess.Popen(
            [sys.executable, "-m", "hybrid_deepc.cli", *arguments, "--force", *COMMAND],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            preexec_fn=default_interrupt,
        )
        try:
            deadline = time.monotonic() + 300
            while len(store.rows()) < after and process.poll() is None:
                assert time.monotonic() < deadline, "the sweep made no progress"
                time.sleep(0.01)
            time.sleep(delay)
            process.send_signal(signal.SIGSTOP)
            if process.poll() is None and len(store.rows()) < CELLS:
                process.send_signal(signal_number)
                process.send_signal(signal.SIGCONT)
                _, stderr = process.communicate(timeout=120)
                break
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        for path in store.rows_folder.glob("*.json"):
            path.unlink()
    else:
        pytest.fail("the sweep finished every time before it could be interrupted")
    expected_status = 130 if signal_number == signal.SIGINT else -signal.SIGKILL
    assert process.returncode == expected_status, (moment, stderr.decode())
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
