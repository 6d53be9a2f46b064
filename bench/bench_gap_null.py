"""The reality-gap report's null calibration on a replication (issue 15).

``python -m bench gap_null`` splits the 100 simulated MC-EC runs of ``make gap``
(``GAP_OUT``, default ``out/gap``: its ``replicate`` and ``transitions``) into 10 "real" and 90
"simulated" runs, 200 times (the dynamics on 40 of the splits), and prints the coverage of 0 by
the reward and cost CIs, the rank and occupancy tests' rejection rates, and the dynamics' flag
rate (:func:`metanav.pipeline.gap.calibrate.null_calibration`). ``--quick``: 50 splits, 10 with
dynamics.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from metanav.core.table import TransitionTable
from metanav.core.traces import traces_dataset
from metanav.pipeline.gap.calibrate import CalibrationOptions, null_calibration


def run(quick: bool = False) -> dict[str, Any]:
    root = Path(os.environ.get("GAP_OUT", "out/gap"))
    if not (root / "replicate").exists():
        print(f"   skipped: no {root / 'replicate'}; run `make gap GAP_OUT={root}` first")
        return {"skipped": f"no {root / 'replicate'}"}
    pool = traces_dataset(root / "replicate" / "traces.parquet").to_table().to_pandas()
    table = TransitionTable.read(root / "transitions")
    options = CalibrationOptions(
        repetitions=50 if quick else 200,
        real_runs=10,
        dynamics_repetitions=10 if quick else 40,
    )
    summary = null_calibration(pool, table, options).summary()
    for key, value in summary.items():
        print(f"   {key}: {value}")
    return summary
