"""Run the benchmarks: ``python -m bench [NAME ...] [--quick]``."""

from __future__ import annotations

import importlib
import json
import platform
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    quick = "--quick" in argv
    names = [a for a in argv if not a.startswith("-")]
    modules = sorted(p.stem for p in HERE.glob("bench_*.py"))
    chosen = [m for m in modules if not names or m.removeprefix("bench_") in names or m in names]
    if not chosen:
        print(f"error: no benchmark named {names!r}; have {modules!r}", file=sys.stderr)
        return 1
    results_dir = HERE / "results"
    results_dir.mkdir(exist_ok=True)
    for name in chosen:
        print(f"== {name}", flush=True)
        module = importlib.import_module(f"bench.{name}")
        started = time.perf_counter()
        figures = module.run(quick=quick)
        record = {
            "benchmark": name,
            "quick": quick,
            "seconds": round(time.perf_counter() - started, 1),
            "machine": {"python": platform.python_version(), "cpus": __import__("os").cpu_count()},
            "figures": figures,
        }
        # a quick run does not replace the full run's figures, which the docs cite
        out = results_dir / (f"{name}.quick.json" if quick else f"{name}.json")
        out.write_text(json.dumps(record, indent=2, sort_keys=True, default=str) + "\n")
        print(f"   -> {out.relative_to(HERE.parent)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
