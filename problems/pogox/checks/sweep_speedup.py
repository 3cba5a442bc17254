"""The speed-up of ``hybrid-deepc sweep`` on Ray over the serial backend, side by side.

::

    python -m problems.pogox.checks.sweep_speedup                  # 8 cells of 3 cycles
    python -m problems.pogox.checks.sweep_speedup --seeds 8 --cycles 10   # 16 cells of 10

The sweep is ``pogox run --cycles C --noise`` over controller (dapc, sd-mpc)
x seed (0 .. S-1). The shared work (the mattress dataset and its plans) is
made first and not timed. Then the same cells run serially and on a local Ray
of ``--workers`` CPUs, each into a fresh folder, and the finished serial sweep
is run once more (every cell skipped). Printed: the seconds of each, Ray's
start-up apart, the speed-ups with and without it, the load average before
and after, and whether the rows agree (the deterministic columns, bit for
bit). Written to ``--out``: ``speedup.json`` and the two result folders.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

from hybrid_deepc.sweep.backends import RayBackend, SerialBackend
from hybrid_deepc.sweep.engine import plan_sweep, run_sweep
from hybrid_deepc.sweep.grid import SweepSpec
from hybrid_deepc.sweep.shared import produce
from hybrid_deepc.sweep.store import ResultStore, Row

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


def measure(seeds: int, cycles: int, workers: int, out: Path) -> dict[str, Any]:
    """Run the sweep serially, on Ray and once more finished; the timings and the check."""
    command = ("pogox", "run", "--cycles", str(cycles), "--noise")
    axes = {"controller": ("dapc", "sd-mpc"), "seed": tuple(str(s) for s in range(seeds))}
    spec = SweepSpec(command, axes)
    for stage in plan_sweep(spec, ResultStore(out / "serial"), force=True).shared:
        for work in stage:
            produce(work)
    report: dict[str, Any] = {"cells": len(spec.cells()), "cycles": cycles}
    report |= {"workers": workers, "cpus": os.cpu_count(), "load_before": load()}
    start = time.perf_counter()
    serial = run_sweep(spec, out / "serial", SerialBackend(), force=True)
    report["serial_s"] = time.perf_counter() - start
    start = time.perf_counter()
    backend = RayBackend(num_cpus=workers)
    report["ray_start_s"] = time.perf_counter() - start
    try:
        start = time.perf_counter()
        ray = run_sweep(spec, out / "ray", backend, force=True)
        report["ray_s"] = time.perf_counter() - start
    finally:
        start = time.perf_counter()
        backend.close()
        report["ray_shutdown_s"] = time.perf_counter() - start
    start = time.perf_counter()
    rerun = run_sweep(spec, out / "serial", SerialBackend())
    report["rerun_finished_s"] = time.perf_counter() - start
    report["rerun_cells_run"] = rerun.ran
    report["load_after"] = load()
    serial_s, ray_s, start_s = (float(report[k]) for k in ("serial_s", "ray_s", "ray_start_s"))
    report["speedup"] = serial_s / ray_s
    report["speedup_with_start"] = serial_s / (start_s + ray_s)
    report["errors"] = serial.errors + ray.errors
    report["rows_agree"] = deterministic(serial.rows) == deterministic(ray.rows)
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
        f"serial {report['serial_s']:.1f} s, Ray {args.workers} workers {report['ray_s']:.1f} s "
        f"(+ start {report['ray_start_s']:.1f} s): speed-up {report['speedup']:.2f}x "
        f"({report['speedup_with_start']:.2f}x with the start); rerun of the finished sweep "
        f"{report['rerun_finished_s']:.1f} s ({report['rerun_cells_run']} cells run); "
        f"rows agree: {report['rows_agree']}; load average before {report['load_before']}, "
        f"after {report['load_after']} on {report['cpus']} CPUs"
    )
    return 0 if report["rows_agree"] and not report["errors"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
