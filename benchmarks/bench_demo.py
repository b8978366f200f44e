"""Benchmark of the first ``cdis demo`` after installation against the second one.

A fresh installation has no numba cache, so its first run compiles every kernel it uses.
This script runs ``cdis demo`` twice as whole processes with ``NUMBA_CACHE_DIR`` (and the
plugin index folder ``CDIS_CACHE_DIR``) pointed at one new empty folder: the first run is
the cold one, the second finds everything compiled. It reports wall and CPU seconds of both,
the ratio, and the per-step times the demo prints.

Budget (issue #14): the cold run <= 1.5x the warm run.

    python benchmarks/bench_demo.py [--preset small] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RATIO_BUDGET = 1.5


def _demo(out: Path, cache: Path, preset: str, seed: int) -> tuple[float, float, list[str]]:
    """(wall s, CPU s, the step lines) of one ``cdis demo`` process."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache / "numba"), CDIS_CACHE_DIR=str(cache))
    argv = [sys.executable, "-c", "from cdis_toolkit.cli import main; main()", "demo",
            "--out", str(out), "--preset", preset, "--seed", str(seed)]
    start = time.perf_counter()
    child = subprocess.Popen(argv, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                             text=True)
    output = child.stdout.read() if child.stdout else ""
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - start
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"cdis demo failed:\n{output[-2000:]}")
    steps = [line.strip() for line in output.splitlines() if re.search(r"\(\d+\.\d+ s\)$", line)]
    return wall, usage.ru_utime + usage.ru_stime, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="small", choices=["tiny", "small"])
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="cdis-bench-demo-") as folder:
        root = Path(folder)
        cold = _demo(root / "cold", root / "cache", args.preset, args.seed)
        warm = _demo(root / "warm", root / "cache", args.preset, args.seed)
    for name, (wall, cpu, steps) in (("cold (empty numba cache)", cold), ("warm", warm)):
        print(f"{name}: wall {wall:.1f} s, CPU {cpu:.1f} s")
        for step in steps:
            print(f"    {step}")
    ratio = cold[0] / warm[0]
    print(f"cold / warm wall: {ratio:.2f} (budget {RATIO_BUDGET}: "
          f"{'ok' if ratio <= RATIO_BUDGET else 'OVER'}); CPU ratio {cold[1] / warm[1]:.2f}")
    print(f"load average: {', '.join(f'{x:.1f}' for x in os.getloadavg())}")


if __name__ == "__main__":
    main()
