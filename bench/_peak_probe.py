"""One step of a replication in a fresh process, and its peak memory (``python -m
bench._peak_probe``).

``replicate TABLE TASK OUT RUNS WORKERS`` runs the paper's four agents (``cost ops``, seed 0)
into ``OUT``; ``summary OUT`` summarises ``OUT``'s traces (``summary.json``); ``figures OUT``
draws its figures. Prints one JSON line: the wall and CPU seconds, this process's peak
resident memory (``parent_peak_mb``, VmHWM: a fresh process, so nothing measured before
counts) and the largest peak of its worker processes (``worker_peak_mb``,
``RUSAGE_CHILDREN``: the waited-for children, i.e. the pool's workers once it has shut down).
"""

from __future__ import annotations

import json
import resource
import sys
import time
from pathlib import Path


def main(argv: list[str]) -> int:
    from bench._rss import peak_mb

    began, began_cpu = time.perf_counter(), time.process_time()
    figures: dict[str, object] = {}
    if argv[0] == "replicate":
        from metanav.agents.registry import PAPER_AGENTS
        from metanav.sim.replicate import replicate

        table, task, out, runs, workers = argv[1:6]
        result = replicate(
            Path(table),
            Path(task),
            Path(out),
            agents=PAPER_AGENTS,
            runs=int(runs),
            seed=0,
            cost="ops",
            workers=int(workers),
            progress=False,
        )
        figures["runs_wall_s"] = round(result.seconds, 2)
        figures["runs_cpu_s"] = round(result.cpu_seconds, 2)
    elif argv[0] == "summary":
        from metanav.sim.summary import summary_from_traces

        summary_from_traces(Path(argv[1]))
    elif argv[0] == "figures":
        from metanav.sim.figures import figures_from_traces

        figures_from_traces(Path(argv[1]))
    else:
        print(
            f"error: unknown step {argv[0]!r}; give replicate, summary or figures", file=sys.stderr
        )
        return 1
    children = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024
    figures.update(
        {
            "wall_s": round(time.perf_counter() - began, 2),
            "parent_cpu_s": round(time.process_time() - began_cpu, 2),
            "parent_peak_mb": round(peak_mb(), 1),
            "worker_peak_mb": round(children, 1) if children else None,
        }
    )
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
