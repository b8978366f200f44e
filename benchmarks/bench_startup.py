"""Benchmark of ``cdis`` start-up: ``--version`` and every ``--help``, whole processes.

Each command line runs ``--repeats`` times in a fresh interpreter; the median and minimum
wall time and the peak RSS are reported beside two floors measured in the same run: a bare
``python -c pass`` and ``python -c "import click"`` (what any click program pays). The
console script's own interpreter is used (``sys.executable``), so the editable install and
the plugin index are those of this environment.

Budget (issue #14): ``cdis --version`` and any ``--help`` <= 0.4 s.

    python benchmarks/bench_startup.py [--repeats 11]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

BUDGET_S = 0.4
COMMANDS = ("convert", "demo", "evaluate", "masks", "plugins", "render", "segment",
            "superpoints")


def _once(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, peak RSS MB) of one child process."""
    start = time.perf_counter()
    child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    child.returncode = os.waitstatus_to_exitcode(status)
    if child.returncode:
        raise SystemExit(f"{' '.join(argv)} failed with status {child.returncode}")
    return wall, usage.ru_maxrss / 1024


def measure(argv: list[str], repeats: int) -> dict[str, float]:
    _once(argv)  # warm the page cache and the plugin index
    runs = [_once(argv) for _ in range(repeats)]
    walls = [w for w, _ in runs]
    return {"median_s": statistics.median(walls), "min_s": min(walls),
            "rss_mb": max(r for _, r in runs)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=11)
    args = parser.parse_args()
    python = sys.executable
    cdis = [python, "-c", "from cdis_toolkit.cli import main; main()"]
    lines = [("python -c pass (floor)", [python, "-c", "pass"], False),
             ("python -c 'import click' (floor)", [python, "-c", "import click"], False),
             ("cdis --version", [*cdis, "--version"], True),
             ("cdis --help", [*cdis, "--help"], True)]
    lines += [(f"cdis {name} --help", [*cdis, name, "--help"], True) for name in COMMANDS]
    print(f"{'command':<34} {'median s':>9} {'min s':>7} {'RSS MB':>7}  budget {BUDGET_S} s")
    for label, argv, budgeted in lines:
        result = measure(argv, args.repeats)
        verdict = ("" if not budgeted else "  ok" if result["median_s"] <= BUDGET_S
                   else "  OVER")
        print(f"{label:<34} {result['median_s']:>9.3f} {result['min_s']:>7.3f} "
              f"{result['rss_mb']:>7.0f}{verdict}")
    print(f"load average: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
