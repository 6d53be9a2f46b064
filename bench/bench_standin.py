"""The robot stand-in: time, size and peak memory of ``metanav synth explore`` per bag format.

Target (issue 2): the paper's 13-hour exploration generated and written in at most 2-3 minutes.
Each format variant is recorded in its own subprocess (so that its peak RSS, VmHWM, is its own),
with the same seed, and the bag is deleted afterwards. Full run: 13 hours, one repetition per
variant (each bag is about a gigabyte uncompressed and takes up to three minutes with bz2, so
seven variants already take about eight minutes); ``quick``: a quarter of an hour, the median of
three repetitions.
"""

from __future__ import annotations

import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

from metanav.standin.recorder import FORMATS

_CHILD = """
import json, sys, time
from pathlib import Path
from metanav.standin.explore import ExploreConfig, synth_explore

def peak_mb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")

out, hours, fmt, comp = Path(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4]
started = time.perf_counter()
result = synth_explore(out, ExploreConfig(hours=hours, seed=0, fmt=fmt, compression=comp),
                       show_progress=False)
seconds = time.perf_counter() - started
size = sum(p.stat().st_size for p in out.rglob("*")) if out.is_dir() else out.stat().st_size
print(json.dumps({"seconds": seconds, "simulate_s": result.simulate_s, "write_s": result.write_s,
                  "bytes": size, "rss_mb": peak_mb(), "odom": result.counts["odom"],
                  "messages": sum(result.counts.values()), "actions": result.actions}))
"""


def _one(root: Path, hours: float, fmt: str, comp: str) -> dict[str, Any]:
    out = root / ("bench" + {"ros1": ".bag", "mcap": ".mcap"}.get(fmt, ""))
    done = subprocess.run(
        [sys.executable, "-c", _CHILD, str(out), str(hours), fmt, comp],
        check=True,
        capture_output=True,
        text=True,
    )
    shutil.rmtree(out) if out.is_dir() else out.unlink()
    shutil.rmtree(root / "bench.truth")
    figures: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return figures


def run(quick: bool) -> dict[str, Any]:
    hours, repeats = (0.25, 3) if quick else (13.0, 1)
    figures: dict[str, Any] = {"hours": hours, "repetitions": repeats, "variants": {}}
    with tempfile.TemporaryDirectory(prefix="bench_standin_") as tmp:
        for fmt, comps in FORMATS.items():
            for comp in comps:
                runs = [_one(Path(tmp), hours, fmt, comp) for _ in range(repeats)]
                row = {
                    key: statistics.median(r[key] for r in runs)
                    for key in ("seconds", "simulate_s", "write_s", "rss_mb")
                }
                row |= {k: runs[0][k] for k in ("bytes", "odom", "messages", "actions")}
                row["mb"] = round(row["bytes"] / 1e6, 1)
                row["within_3_min"] = (row["seconds"] <= 180) if not quick else None
                figures["variants"][f"{fmt}/{comp}"] = row
                print(
                    f"   {fmt:13s} {comp:5s} {row['seconds']:7.1f} s  {row['mb']:8.1f} MB  "
                    f"peak {row['rss_mb']:6.0f} MB  ({row['odom']} odometry messages)",
                    flush=True,
                )
    return figures
