"""The speed-up of ``hybrid-deepc sweep`` on Ray over the serial backend, side by side.

::

    python -m problems.pogox.checks.sweep_speedup                  # 8 cells of 3 cycles
    python -m problems.pogox.checks.sweep_speedup --seeds 8 --cycles 10   # 16 cells of 10

The sweep is ``pogox run --cycles C --noise`` over controller (dapc, sd-mpc)
x seed (0 .. S-1). The shared work (the mattress dataset and its plans) is
made first and not timed. Then the same cells run as ``hybrid-deepc sweep``
commands, each in a fresh process (``--force``: every cell runs), serially
and on a local Ray of ``--workers`` CPUs, alternately ``--repeats`` times
(medians), and the finished serial sweep once more (every cell skipped). Each
timed sweep starts alike: its shared stage finds the caches valid.

Printed: each command's wall time (Python's start, the imports and Ray's
start-up included) and the sweep's own (as its summary line says), the
speed-ups; the CPU seconds of every process of each command (Ray's own
processes and workers included) and their ratio, the cores each command got
(CPU / wall) and the cores the rest of the machine left idle (on a machine
loaded by others, a command gets a share of the cores, not the cores); the
cells' own seconds summed (each row's ``wall_s``) and the seconds each
command spent outside its cells (per worker on Ray); the rerun's share of the
first run, the load average before and after, and whether the rows agree (the
deterministic columns, bit for bit). Written to ``--out``: ``speedup.json``
(every run, the CPU seconds by process, the commands) and the result folders.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import threading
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


def idle_s() -> float:
    """CPU seconds the whole machine has spent idle since boot (all cores, ``/proc/stat``)."""
    fields = Path("/proc/stat").read_text().split("\n", 1)[0].split()
    return (int(fields[4]) + int(fields[5])) / TICKS  # idle + iowait


#: Seconds between two samples of the CPU times of a command's processes.
SAMPLE_S = 0.2
#: Clock ticks per second of ``/proc`` times.
TICKS = os.sysconf("SC_CLK_TCK")


def cpu_of_tree(root: int, seen: dict[int, float], names: dict[int, str]) -> int:
    """Record the CPU seconds (user + system) and the names of ``root`` and every process under it.

    A process's name is the last :func:`program_name` of its command line.
    Returns how many other scheduling groups have a process running now: with
    the kernel's autogroups (``/proc/sys/kernel/sched_autogroup_enabled``) each
    session gets a fair share of the cores however many processes it runs, and
    Ray's workers are in the sweep's session.
    """
    parents: dict[int, int] = {}
    times: dict[int, float] = {}
    running: set[str] = set()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat[stat.rindex(")") + 2 :].split()
            group = (entry / "autogroup").read_text().split() if fields[0] == "R" else []
            running.update(group[:1])  # a kernel thread has none
        except OSError:
            continue
        parents[int(entry.name)] = int(fields[1])
        times[int(entry.name)] = (int(fields[11]) + int(fields[12])) / TICKS
    tree, grew = {root}, True
    while grew:
        below = {pid for pid, parent in parents.items() if parent in tree} - tree
        tree |= below
        grew = bool(below)
    for pid in tree & times.keys():
        seen[pid] = max(seen.get(pid, 0.0), times[pid])
        try:
            words = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        name = program_name(words)
        if name != "?" or pid not in names:  # an ended process has no command line
            names[pid] = name
    try:
        ours = Path(f"/proc/{root}/autogroup").read_text().split()[0]
    except OSError:
        ours = ""
    return len(running - {ours, Path("/proc/self/autogroup").read_text().split()[0]})


def program_name(words: list[bytes]) -> str:
    """What a command line runs: a Python program's script or module, else the program.

    Ray's workers name themselves ``ray::<class>[.<method running>]``: the method is dropped.
    """
    program = [w.decode(errors="replace") for w in words if w]
    if not program:
        return "?"
    if not Path(program[0]).name.startswith("python"):
        return Path(program[0]).name.split(".")[0]
    rest = [w for w in program[1:] if not w.startswith("-")]
    return "python -c" if "-c" in program[1:2] else Path(rest[0]).name if rest else "python"


def timed(arguments: list[str]) -> dict[str, Any]:
    """Run ``hybrid-deepc ARGUMENTS`` in a fresh process and measure it.

    Returns the command's wall time (``wall_s``), the sweep's own (``sweep_s``,
    what its summary line says: after Python's start and the imports), the CPU
    seconds of the command and every process under it (``cpu_s``: Ray's
    processes and workers included; sampled every :data:`SAMPLE_S`, so up to
    that much of each process's last CPU time is missed), the cores the rest of
    the machine left idle meanwhile (``idle_cores``) and the median number of
    other sessions with a process running (``other_sessions_running``).
    """
    seen: dict[int, float] = {}
    names: dict[int, str] = {}
    idle = idle_s()
    start = time.perf_counter()
    process = subprocess.Popen(
        [sys.executable, "-m", "hybrid_deepc.cli", *arguments],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(process.stderr or ()), daemon=True)
    reader.start()
    others: list[int] = []
    try:
        while process.poll() is None:
            others.append(cpu_of_tree(process.pid, seen, names))
            time.sleep(SAMPLE_S)
    finally:
        if process.poll() is None:  # the measurement failed: stop the command too
            process.kill()
            process.wait()
    wall = time.perf_counter() - start
    idle_cores = (idle_s() - idle) / wall
    reader.join()
    stderr = "".join(lines)
    found = SUMMARY.search(stderr)
    if process.returncode != 0 or found is None:
        raise SystemExit(f"hybrid-deepc {' '.join(arguments)} failed:\n{stderr[-2000:]}")
    return {
        "wall_s": wall,
        "sweep_s": float(found.group(1)),
        "cpu_s": sum(seen.values()),
        "idle_cores": idle_cores,
        "cores_used": sum(seen.values()) / wall,
        "other_sessions_running": statistics.median(others) if others else 0.0,
        "cpu_by_process": by_name(seen, names),
    }


def by_name(seen: dict[int, float], names: dict[int, str]) -> dict[str, float]:
    """CPU seconds summed by process name, largest first."""
    total: dict[str, float] = {}
    for pid, seconds in seen.items():
        name = names.get(pid, "?")
        total[name] = total.get(name, 0.0) + seconds
    return dict(sorted(total.items(), key=lambda item: -item[1]))


def cell_seconds(rows: list[Row]) -> float:
    """Seconds the cells of a table took, summed (each row's ``wall_s``: the cell's own run)."""
    return sum(float(row["wall_s"]) for row in rows)


def measure(seeds: int, cycles: int, workers: int, repeats: int, out: Path) -> dict[str, Any]:
    """Run the sweep serially and on Ray, alternately, then the finished one again.

    Both backends start from the same state: the shared work (the dataset and
    the plans) is made once before anything is timed, so each timed sweep's
    shared stage only finds the caches valid, in a fresh process each time.
    """
    command = ["pogox", "run", "--cycles", str(cycles), "--noise"]
    axes = {"controller": ("dapc", "sd-mpc"), "seed": tuple(str(s) for s in range(seeds))}
    spec = SweepSpec(tuple(command), axes)
    for stage in plan_sweep(spec, ResultStore(out / "serial"), force=True).shared:
        for work in stage:
            produce(work)
    grid = [f"--grid=controller={','.join(axes['controller'])}"]
    grid += [f"--grid=seed={','.join(axes['seed'])}", "--no-progress"]
    arguments = {
        "serial": ["sweep", "--backend", "serial", "--out", str(out / "serial"), *grid],
        "ray": ["sweep", "--num-cpus", str(workers), "--out", str(out / "ray"), *grid],
    }
    report: dict[str, Any] = {"cells": len(spec.cells()), "cycles": cycles, "workers": workers}
    report |= {"cpus": os.cpu_count(), "load_before": load()}
    for name, words in arguments.items():
        report[f"{name}_command"] = "hybrid-deepc " + " ".join([*words, "--force", "--", *command])
    runs: dict[str, list[dict[str, Any]]] = {"serial": [], "ray": []}
    for _ in range(repeats):
        for name, words in arguments.items():
            measured = timed([*words, "--force", "--", *command])
            measured["cells_s"] = cell_seconds(read_table(out / name))
            measured["load_1min"] = load()[0]
            runs[name].append(measured)
    report["rerun_finished_s"] = timed([*arguments["serial"], "--", *command])["wall_s"]
    report["load_after"] = load()
    report["runs"] = runs
    median = {
        name: {
            key: statistics.median(run[key] for run in values)
            for key in values[0]
            if key != "cpu_by_process"
        }
        for name, values in runs.items()
    }
    serial, ray = median["serial"], median["ray"]
    report["serial"], report["ray"] = serial, ray
    report["speedup"] = serial["wall_s"] / ray["wall_s"]
    report["speedup_sweep"] = serial["sweep_s"] / ray["sweep_s"]
    report["cpu_ratio"] = ray["cpu_s"] / serial["cpu_s"]
    # what a Ray sweep spends outside its cells, per worker, beyond what a serial one does
    report["overhead_serial_s"] = serial["wall_s"] - serial["cells_s"]
    report["overhead_ray_s"] = ray["wall_s"] - ray["cells_s"] / workers
    report["cell_slowdown"] = ray["cells_s"] / serial["cells_s"]
    report["rerun_ratio"] = report["rerun_finished_s"] / serial["wall_s"]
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
    parser.add_argument("--repeats", type=int, default=1, help="serial/Ray pairs (medians)")
    parser.add_argument("--out", type=Path, default=Path("runs/sweep-speedup"))
    args = parser.parse_args()
    out = args.out / f"{2 * args.seeds}x{args.cycles}"
    report = measure(args.seeds, args.cycles, args.workers, args.repeats, out)
    (out / "speedup.json").write_text(json.dumps(report, indent=2))
    serial, ray = report["serial"], report["ray"]
    print(
        f"{report['cells']} cells of pogox run --cycles {args.cycles} --noise, median of "
        f"{args.repeats}: serial {serial['wall_s']:.1f} s, Ray {args.workers} workers "
        f"{ray['wall_s']:.1f} s: speed-up {report['speedup']:.2f}x (the sweeps alone, without "
        f"Python's start and the imports: {serial['sweep_s']:.1f} s and {ray['sweep_s']:.1f} s, "
        f"{report['speedup_sweep']:.2f}x)\n"
        f"CPU seconds (every process): serial {serial['cpu_s']:.1f}, Ray {ray['cpu_s']:.1f} "
        f"({report['cpu_ratio']:.2f}x); cores used: serial {serial['cores_used']:.2f}, "
        f"Ray {ray['cores_used']:.2f}; cores the machine left idle: serial "
        f"{serial['idle_cores']:.2f}, Ray {ray['idle_cores']:.2f}; other sessions running "
        f"(median): serial {serial['other_sessions_running']:.0f}, "
        f"Ray {ray['other_sessions_running']:.0f}\n"
        f"cells: serial {serial['cells_s']:.1f} s in all, Ray {ray['cells_s']:.1f} s "
        f"({report['cell_slowdown']:.2f}x); outside the cells: serial "
        f"{report['overhead_serial_s']:.1f} s, Ray {report['overhead_ray_s']:.1f} s per worker\n"
        f"rerun of the finished sweep {report['rerun_finished_s']:.1f} s "
        f"({report['rerun_ratio']:.2f} of the first); rows agree: {report['rows_agree']}; "
        f"load average before {report['load_before']}, after {report['load_after']} "
        f"on {report['cpus']} CPUs"
    )
    return 0 if report["rows_agree"] and not report["errors"] else 1


if __name__ == "__main__":
    raise SystemExit(main())
