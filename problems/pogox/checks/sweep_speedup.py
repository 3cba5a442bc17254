"""The speed-up of ``hybrid-deepc sweep`` on Ray over the serial backend, side by side.

::

    python -m problems.pogox.checks.sweep_speedup                  # 8 cells of 3 cycles
    python -m problems.pogox.checks.sweep_speedup --seeds 8 --cycles 10   # 16 cells of 10

The sweep is ``pogox run --cycles C --noise`` over controller (dapc, sd-mpc)
x seed (0 .. S-1). The shared work (the mattress dataset and its plans) is
made first and not timed. Then the same cells run as two ``hybrid-deepc
sweep`` commands, each in a fresh process (``--force``: every cell runs),
serially and on a local Ray of ``--workers`` CPUs, and the finished serial
sweep once more (every cell skipped). Printed: each command's wall time
(Python's start, the imports and Ray's start-up included) and the sweep's own
(as its summary line says), the speed-ups, the rerun's share of the first
run, the load average before and after, and whether the rows agree (the
deterministic columns, bit for bit). Written to ``--out``: ``speedup.json``
(with the two commands) and the two result folders.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from hybrid_deepc.sweep.engine import plan_sweep
from hybrid_deepc.sweep.grid import SweepSpec
from hybrid_deepc.sweep.shared import produce
from hybrid_deepc.sweep.store import ResultStore, Row, read_table

#: The summary line of ``hybrid-deepc sweep`` (stderr): the sweep's own seconds.
SUMMARY = re.compile(r"\(([0-9.]+) s on (?:serial|ray)\)")
#: Columns that measure time or memory (they differ between any two runs).
TIMING = ("wall_s", "host", "solve_ms.", "step_ms_", "rss_mb.", "gc.", "steps_over_period")


def deterministic(rows: list[Row]) -> list[str]:
    """The rows without their timing columns, as text (NaN equals NaN)."""
    return [
        json.dumps({k: v for k, v in row.items() if not k.startswith(TIMING)}, sort_keys=True)
        for row in rows
    ]


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(value, 2) for value in os.getloadavg()]


def timed(arguments: list[str]) -> tuple[float, float]:
    """Run ``hybrid-deepc ARGUMENTS`` in a fresh process: its wall time and the sweep's own (s).

    The sweep's own time is what its summary line says (after Python's start,
    the imports and Ray's start-up).
    """
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-m", "hybrid_deepc.cli", *arguments],
        capture_output=True,
        text=True,
        check=False,
    )
    wall = time.perf_counter() - start
    found = SUMMARY.search(done.stderr)
    if done.returncode != 0 or found is None:
        raise SystemExit(f"hybrid-deepc {' '.join(arguments)} failed:\n{done.stderr[-2000:]}")
    return wall, float(found.group(1))


def measure(seeds: int, cycles: int, workers: int, out: Path) -> dict[str, Any]:
    """Run the sweep serially, on Ray, and the finished one again; the timings and the check."""
    command = ["pogox", "run", "--cycles", str(cycles), "--noise"]
    axes = {"controller": ("dapc", "sd-mpc"), "seed": tuple(str(s) for s in range(seeds))}
    spec = SweepSpec(tuple(command), axes)
    for stage in plan_sweep(spec, ResultStore(out / "serial"), force=True).shared:
        for work in stage:
            produce(work)
    grid = [f"--grid=controller={','.join(axes['controller'])}"]
    grid += [f"--grid=seed={','.join(axes['seed'])}", "--no-progress"]
    serial = ["sweep", "--backend", "serial", "--out", str(out / "serial"), *grid]
    ray = ["sweep", "--num-cpus", str(workers), "--out", str(out / "ray"), *grid]
    report: dict[str, Any] = {"cells": len(spec.cells()), "cycles": cycles, "workers": workers}
    report |= {"cpus": os.cpu_count(), "load_before": load()}
    report["serial_command"] = "hybrid-deepc " + " ".join([*serial, "--force", "--", *command])
    report["ray_command"] = "hybrid-deepc " + " ".join([*ray, "--force", "--", *command])
    report["serial_s"], report["serial_sweep_s"] = timed([*serial, "--force", "--", *command])
    report["ray_s"], report["ray_sweep_s"] = timed([*ray, "--force", "--", *command])
    report["rerun_finished_s"], _ = timed([*serial, "--", *command])
    report["load_after"] = load()
    report["speedup"] = report["serial_s"] / report["ray_s"]
    report["speedup_sweep"] = report["serial_sweep_s"] / report["ray_sweep_s"]
    report["rerun_ratio"] = report["rerun_finished_s"] / report["serial_s"]
    rows = {name: read_table(out / name) for name in ("serial", "ray")}
    report["errors"] = [r["error"] for r in rows["serial"] + rows["ray"] if r["status"] != "ok"]
    report["rows_agree"] = deterministic(rows["serial"]) == deterministic(rows["ray"])
    return report


def main() -> int:
    """Entry point (``python -m problems.pogox.checks.sweep_speedup``)."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=4, help="noise seeds (cells: 2 x seeds)")
    parser.add_argument("--cycles", type=int, default=3, help="plan periods per run")
    parser.add_argument("--workers", type=int, default=2, help="CPUs of the local Ray")
    parser.add_argument("--out", type=Path, default=Path("runs/sweep-speedup"))
    args = parser.parse_args()
    out = args.out / f"{2 * args.seeds}x{args.cycles}"
    report = measure(args.seeds, args.cycles, args.workers, out)
    (out / "speedup.json").write_text(json.dumps(report, indent=2))
    print(
        f"{report['cells']} cells of pogox run --cycles {args.cycles} --noise: "
        f"serial {report['serial_s']:.1f} s, Ray {args.workers} workers {report['ray_s']:.1f} s: "
        f"speed-up {report['speedup']:.2f}x (the sweeps alone, without Python's and Ray's "
        f"start: {report['serial_sweep_s']:.1f} s and {report['ray_sweep_s']:.1f} s, "
        f"{report['speedup_sweep']:.2f}x); rerun of the finished sweep "
        f"{report['rerun_finished_s']:.1f} s ({report['rerun_ratio']:.2f} of the first); "
        f"rows agree: {report['rows_agree']}; load average before {report['load_before']}, "
        f"after {report['load_after']} on {report['cpus']} CPUs"
    )
    return 0 if report["rows_agree"] and not report["errors"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
