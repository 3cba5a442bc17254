"""The same sweep on a local Ray of 2 CPUs and serially: the same rows; no Ray process left."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from hybrid_deepc.cli import main
from hybrid_deepc.sweep import backends
from hybrid_deepc.sweep.engine import run_sweep
from hybrid_deepc.sweep.grid import SweepSpec
from hybrid_deepc.sweep.store import ResultStore, read_table
from tests.interrupt import default_interrupt
from tests.sweep.cells import CRASH, interval

pytestmark = pytest.mark.integration

#: Columns that measure time or memory: they differ between any two runs.
TIMING = ("wall_s", "host", "solve_ms.", "step_ms_", "rss_mb.", "gc.", "steps_over_period")


def processes_under(folder: Path) -> list[int]:
    """Process ids whose command line names ``folder`` (a Ray instance's session files)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
        except OSError:
            continue
        if str(folder) in command:
            found.append(int(entry.name))
    return found


@pytest.fixture
def ray_folder() -> Iterator[Path]:
    """A short session folder for the local Ray (its socket paths must stay short)."""
    folder = Path(tempfile.mkdtemp(prefix="hdray", dir="/tmp"))
    yield folder
    shutil.rmtree(folder, ignore_errors=True)


def deterministic(row: dict[str, object]) -> str:
    """The row without its timing columns, as text (NaN compares equal to NaN)."""
    kept = {k: v for k, v in row.items() if not k.startswith(TIMING)}
    return json.dumps(kept, sort_keys=True)


def test_ray_and_serial_give_the_same_rows_and_ray_leaves_no_process(
    tmp_path: Path,
    mattress_folder: Path,
    ray_folder: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    running_at_close: list[int] = []
    close = backends.RayBackend.close

    def counting_close(self: backends.RayBackend) -> None:
        running_at_close.extend(processes_under(ray_folder))
        close(self)

    monkeypatch.setattr(backends.RayBackend, "close", counting_close)
    command = ["--", "pogox", "run", "--reference", "recorded", "--cycles", "1", "--noise"]
    command += ["--data", str(mattress_folder)]
    grid = ["--grid", "controller=pd,dapc", "--grid", "seed=0,1"]
    rows = {}
    for backend in ("serial", "ray"):
        arguments = ["sweep", "--backend", backend, "--out", str(tmp_path / backend), "--json"]
        arguments += ["--num-cpus", "2", "--ray-temp-dir", str(ray_folder), "--no-progress"]
        assert main([*arguments, *grid, *command]) == 0, capsys.readouterr().err
        rows[backend] = json.loads(capsys.readouterr().out)
    assert [(r["controller"], r["seed"]) for r in rows["ray"]] == [
        (c, s) for c in ("pd", "dapc") for s in (0, 1)
    ]
    assert all(row["status"] == "ok" and row["cycles"] == 1 for row in rows["ray"])
    assert len({row["height_rmse_m"] for row in rows["ray"]}) == 4  # seeds and controllers differ
    assert list(map(deterministic, rows["ray"])) == list(map(deterministic, rows["serial"]))
    assert running_at_close, "no Ray process seen under its session folder: the check sees none"
    deadline = time.monotonic() + 120
    while (left := processes_under(ray_folder)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"Ray processes left after the sweep: {left}"


def order(rows: dict[str, dict[str, object]]) -> Callable[[str], object]:
    """Sort key of cell keys: their rows' seeds (the table is in cell order)."""
    return lambda key: rows[key]["seed"]


@pytest.mark.slow
def test_ctrl_c_on_ray_keeps_the_finished_rows_and_stops_ray(
    tmp_path: Path, ray_folder: Path
) -> None:
    out = tmp_path / "out"
    command = [sys.executable, "-m", "hybrid_deepc.cli", "sweep", "--out", str(out)]
    command += ["--num-cpus", "2", "--ray-temp-dir", str(ray_folder), "--no-progress"]
    command += ["--grid", "seed=" + ",".join(map(str, range(40))), "--", "lti-demo"]
    command += ["--samples", "20000"]
    store = ResultStore(out)
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, preexec_fn=default_interrupt
    )
    try:
        deadline = time.monotonic() + 300
        while not store.rows() and process.poll() is None:
            assert time.monotonic() < deadline, "the sweep made no progress"
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        _, stderr = process.communicate(timeout=300)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
    assert process.returncode == 130, stderr.decode()
    kept = store.rows()
    assert 1 <= len(kept) < 40
    assert all(row["status"] == "ok" for row in kept.values())
    assert [row["cell"] for row in read_table(out)] == sorted(kept, key=order(kept))
    deadline = time.monotonic() + 120
    while (left := processes_under(ray_folder)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"Ray processes left after Ctrl-C: {left}"


@pytest.fixture(scope="module")
def ray_backend() -> Iterator[backends.RayBackend]:
    """One local Ray of 2 CPUs for the tests of the backend itself."""
    folder = Path(tempfile.mkdtemp(prefix="hdray", dir="/tmp"))
    backend = backends.RayBackend(num_cpus=2, temp_dir=folder)
    yield backend
    backend.close()
    shutil.rmtree(folder, ignore_errors=True)


def test_a_cell_that_kills_its_worker_is_an_error_row(
    tmp_path: Path, ray_backend: backends.RayBackend
) -> None:
    spec = SweepSpec(("crash", "--root", str(tmp_path)), {"x": ("0", "1", "2", "3")})
    outcome = run_sweep(
        spec, tmp_path / "out", ray_backend, progress=False, commands={"crash": CRASH}
    )
    assert [row["status"] for row in outcome.rows] == ["ok", "error", "ok", "error"]
    assert [row.get("square") for row in outcome.rows[::2]] == [0, 4]
    assert all("Worker" in row["error"] for row in outcome.rows[1::2]), outcome.rows
    assert outcome.ran == 4 and not outcome.interrupted


def test_a_whole_node_job_runs_alone_and_one_cpu_jobs_share_the_node(
    tmp_path: Path, ray_backend: backends.RayBackend
) -> None:
    def job(name: str, partner: str | None = None, whole_node: bool = False) -> backends.Job:
        return backends.Job(interval, (tmp_path, name, partner, 120.0), whole_node)

    jobs = [job("a", "b"), job("b", "a"), job("node", whole_node=True), job("c", "d")]
    jobs.append(job("d", "c"))
    ran: dict[str, tuple[float, float]] = {}
    ray_backend.run(jobs, lambda done, value: ran.update({done.args[1]: value}))
    assert sorted(ran) == ["a", "b", "c", "d", "node"]
    assert all(isinstance(value, tuple) for value in ran.values()), ran  # no JobFailure
    start, end = ran.pop("node")
    overlapping = [name for name, (s, e) in ran.items() if s < end and e > start]
    assert not overlapping, f"{overlapping} ran beside the whole-node job"


@pytest.mark.slow
def test_a_sweep_joins_a_running_cluster_by_address(
    tmp_path: Path, ray_folder: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ray = Path(sys.executable).with_name("ray")
    start = [str(ray), "start", "--head", "--block", "--num-cpus", "2", "--port", "0"]
    start += ["--temp-dir", str(ray_folder), "--include-dashboard", "false"]
    head = subprocess.Popen(
        [*start, "--disable-usage-stats"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        address = ""
        deadline = time.monotonic() + 300
        assert head.stdout is not None
        for line in head.stdout:  # the head prints its address once it is up
            if "--address=" in line:
                address = line.split("--address=")[1].split()[0].strip("'\"")
                break
            assert time.monotonic() < deadline, "the Ray head did not start"
        assert address, "the Ray head printed no address"
        arguments = ["sweep", "--address", address, "--out", str(tmp_path), "--json"]
        arguments += ["--no-progress", "--grid", "seed=0,1", "--", "lti-demo"]
        assert main(arguments) == 0, capsys.readouterr().err
        rows = json.loads(capsys.readouterr().out)
        assert [row["status"] for row in rows] == ["ok", "ok"]
        assert processes_under(ray_folder), "the sweep stopped the cluster it joined"
    finally:
        os.killpg(head.pid, signal.SIGTERM)
        head.wait(timeout=120)
    deadline = time.monotonic() + 120
    while (left := processes_under(ray_folder)) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not left, f"Ray processes left after the head stopped: {left}"
