"""Stage 2's cost on top of ingest, and its peak memory (issue 3, "Benchmarks").

On a stand-in 13-hour exploration (``metanav synth explore``, ROS 1, about 936 000 poses and
5 400 actions) it measures, in the same run and on the same bag, medians of:

- ingest alone (``metanav.pipeline.ingest.read.ingest``): the baseline;
- the whole stage (``metanav.pipeline.transitions.estimate.transitions_from_bags``: ingest, then the
  map, the segmentation and the estimate), which is what ``metanav transitions`` runs;
- ``metanav transitions`` and ``metanav ingest`` as commands, once each, for the wall time a user
  sees (it includes the CLI's start-up).

Each measurement runs in a subprocess so that its peak RSS (VmHWM) is its own. Targets: the map,
segmentation and estimate add at most 50 % to ingest's time; peak memory at most 500 MB.
``quick`` records 0.5 h and runs each once.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

_CHILD = """
import json, sys, time
from pathlib import Path

from bench._rss import peak_mb  # the child runs in the repository's root (cwd)
from metanav.pipeline.transitions.estimate import transitions_from_bags
from metanav.pipeline.ingest.read import IngestOptions, ingest

imported_mb = peak_mb()
bag, out, what = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
started = time.perf_counter()
if what == "ingest":
    ingest([bag], out, IngestOptions(), progress=False)
    figures = {}
else:
    _, result = transitions_from_bags([bag], out, progress=False)
    figures = {"states": result.state_map.n_states, "steps": result.segments.steps,
               "untried": len(result.table.untried_pairs())}
seconds = time.perf_counter() - started
print(json.dumps({"seconds": seconds, "rss_mb": peak_mb(), "import_rss_mb": imported_mb,
                  **figures}))
"""


def _child(bag: Path, out: Path, what: str) -> dict[str, Any]:
    shutil.rmtree(out, ignore_errors=True)
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(bag), str(out), what],
        check=True,
        capture_output=True,
        text=True,
        cwd=Path(__file__).resolve().parents[1],
    )
    figures: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return figures


def _command(argv: list[str]) -> float:
    metanav = Path(sys.executable).with_name("metanav")
    started = time.perf_counter()
    subprocess.run([str(metanav), *argv], check=True, capture_output=True)
    return time.perf_counter() - started


def run(quick: bool = False) -> dict[str, Any]:
    from metanav.standin.explore import ExploreConfig, synth_explore

    hours, repeats = (0.5, 1) if quick else (13.0, 3)
    with tempfile.TemporaryDirectory(prefix="bench-transitions-") as tmp:
        root = Path(tmp)
        made = synth_explore(
            root / "explore.bag", ExploreConfig(hours=hours, seed=0), show_progress=False
        )
        ingest_runs, stage_runs = [], []
        for _ in range(repeats):  # interleaved, so that load on the machine hits both alike
            ingest_runs.append(_child(made.bag, root / "ingest", "ingest"))
            stage_runs.append(_child(made.bag, root / "stage", "transitions"))
        ingest_s = statistics.median(r["seconds"] for r in ingest_runs)
        stage_s = statistics.median(r["seconds"] for r in stage_runs)
        cli_ingest_s = _command(["ingest", str(made.bag), "-o", str(root / "cli-ingest")])
        cli_stage_s = _command(["transitions", str(made.bag), "-o", str(root / "cli-stage")])
        bag_mb = made.bag.stat().st_size / 2**20
    added = (stage_s - ingest_s) / ingest_s
    peak = max(r["rss_mb"] for r in stage_runs)
    return {
        "hours": hours,
        "bag_mb": round(bag_mb, 1),
        "actions": made.actions,
        "repeats": repeats,
        "ingest_s": round(ingest_s, 2),
        "transitions_s": round(stage_s, 2),
        "stage2_added_fraction": round(added, 3),
        "target_added_fraction": 0.5,
        "peak_rss_mb": round(peak, 1),
        "ingest_peak_rss_mb": round(max(r["rss_mb"] for r in ingest_runs), 1),
        "import_rss_mb": round(stage_runs[0]["import_rss_mb"], 1),
        "target_peak_rss_mb": 500,
        "states": stage_runs[0]["states"],
        "steps": stage_runs[0]["steps"],
        "untried_pairs": stage_runs[0]["untried"],
        "cli_ingest_s": round(cli_ingest_s, 2),
        "cli_transitions_s": round(cli_stage_s, 2),
    }
