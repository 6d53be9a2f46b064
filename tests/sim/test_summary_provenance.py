"""summary.json carries the provenance the Parquet files do: inputs with sha256, metanav's version,
the parameters (issue 12)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np

from metanav import __version__
from metanav.core.provenance import InputFile, Provenance
from metanav.core.table import TABLE_FILE, TransitionTable
from metanav.sim.replicate import replicate
from metanav.sim.summary import summary_from_traces


def test_summary_json_has_the_traces_provenance(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    counts = rng.integers(0, 3, size=(5, 8, 5))
    counts[np.arange(5), :, np.arange(5)] += 1
    TransitionTable(counts).write(tmp_path / "table", Provenance("transitions", 1))
    task = tmp_path / "task.toml"
    task.write_text("steps = 120\ninitial_states = [0]\n[reward]\nstate = 4\n")
    out = tmp_path / "out"
    replicate(tmp_path / "table", task, out, agents="MF", runs=2, cost="ops", workers=1,
              seed=9, progress=False)  # fmt: skip
    summary_from_traces(out, window=20, hold=30)
    provenance = json.loads((out / "summary.json").read_text())["provenance"]
    assert provenance["schema"] == "summary" and provenance["schema_version"] == 1
    assert provenance["metanav_version"] == __version__
    inputs = {Path(i["path"]).name: i["sha256"] for i in provenance["inputs"]}
    table_file = tmp_path / "table" / TABLE_FILE
    assert inputs[TABLE_FILE] == hashlib.sha256(table_file.read_bytes()).hexdigest()
    assert inputs["task.toml"] == hashlib.sha256(task.read_bytes()).hexdigest()
    assert inputs["traces.parquet"] == InputFile.of(out / "traces.parquet").sha256
    assert provenance["parameters"]["window"] == 20 and provenance["parameters"]["hold"] == 30
    assert provenance["parameters"]["traces"]["seed"] == 9
