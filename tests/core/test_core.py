"""The shared core: provenance, atomic output, the transition table, the CLI's error contract."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from metanav import __version__
from metanav.cli import main
from metanav.core.atomic import ParquetStream, atomic_output
from metanav.core.errors import SchemaError
from metanav.core.provenance import METADATA_KEY, InputFile, Provenance, read_provenance
from metanav.core.schemas import POSES
from metanav.core.table import TransitionTable
from metanav.sim.errors import TableError


def test_input_file_hashes_content(tmp_path: Path) -> None:
    f = tmp_path / "a.bin"
    f.write_bytes(b"abc")
    entry = InputFile.of(f)
    # sha256("abc") is a published test vector (FIPS 180-2).
    assert entry.sha256 == "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
    assert entry.size == 3


def test_atomic_output_has_the_usual_mode(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    with atomic_output(target) as tmp:
        tmp.write_text("whole")
    mask = os.umask(0)
    os.umask(mask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~mask
    assert target.read_text() == "whole"


def test_atomic_output_leaves_nothing_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []


def test_parquet_stream_writes_row_groups_and_provenance(tmp_path: Path) -> None:
    path = tmp_path / "poses.parquet"
    provenance = Provenance(POSES.name, POSES.version, parameters={"spacing": 0.3})
    batch = pa.table(
        {
            "t": [1, 2],
            "x": [0.0, 1.0],
            "y": [0.0, 0.5],
            "yaw": [0.0, 0.1],
            "frame": ["map", "map"],
            "bag": ["b", "b"],
            "topic": ["/odom", "/odom"],
        }
    )
    with ParquetStream(path, POSES.arrow, provenance) as stream:
        stream.write(batch)
        stream.write(batch)
        provenance.summary["rows"] = stream.rows
    assert pq.ParquetFile(path).num_row_groups == 2
    read = read_provenance(path, "poses", POSES.version)
    assert read.summary == {"rows": 4}
    assert read.parameters == {"spacing": 0.3}
    assert read.metanav_version == __version__


def test_parquet_stream_failure_leaves_nothing(tmp_path: Path) -> None:
    path = tmp_path / "poses.parquet"
    with pytest.raises(ValueError), ParquetStream(path, POSES.arrow, Provenance("poses", 1)):
        raise ValueError("bad bag")
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []


def test_read_provenance_refuses_other_versions_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "x.parquet"
    schema = pa.schema([pa.field("a", pa.int64())])
    meta = Provenance("poses", 99).to_json().encode()
    pq.write_table(pa.table({"a": [1]}, schema=schema.with_metadata({METADATA_KEY: meta})), path)
    with pytest.raises(SchemaError, match="schema version 99, newer than the 1"):
        read_provenance(path, "poses", 1)
    with pytest.raises(SchemaError, match="is a 'poses' file, not a 'steps' file"):
        read_provenance(path, "steps", 1)
    plain = tmp_path / "plain.parquet"
    pq.write_table(pa.table({"a": [1]}), plain)
    with pytest.raises(SchemaError, match="has no metanav metadata"):
        read_provenance(plain, "poses", 1)
    # older than any this metanav reads, or no version at all
    for name, raw in (
        ("old", Provenance("poses", 0).to_json()),
        ("unversioned", '{"schema": "poses"}'),
        ("garbled", "{not json"),
    ):
        bad = tmp_path / f"{name}.parquet"
        table = pa.table({"a": [1]}, schema=schema.with_metadata({METADATA_KEY: raw.encode()}))
        pq.write_table(table, bad)
        with pytest.raises(SchemaError, match=r"older than the 1 this|damaged metanav metadata"):
            read_provenance(bad, "poses", 1)


def test_table_probabilities_and_untried_pairs() -> None:
    frame = pd.DataFrame(
        {"state": [0, 0, 1], "action": [0, 0, 1], "next_state": [0, 1, 0], "count": [1, 3, 2]}
    )
    table = TransitionTable.from_frame(frame, n_actions=2)
    probs = table.probabilities()
    assert probs[0, 0].tolist() == [0.25, 0.75]
    assert probs[1, 1].tolist() == [1.0, 0.0]
    assert table.untried_pairs() == [(0, 1), (1, 0)]


def test_table_parquet_round_trip_and_plain_readers(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 4, size=(5, 8, 5))
    counts[2, 3] = 0
    table = TransitionTable(counts, reset_rows=(4,), extra={"timecount": 7})
    path = table.write(tmp_path, Provenance("transitions", 1))
    back = TransitionTable.read(tmp_path)
    assert np.array_equal(back.counts, counts)
    assert back.reset_rows == (4,)
    assert back.extra == {"timecount": 7}
    # a plain reader, without metanav, sees probabilities summing to one per tried pair
    plain = pd.read_parquet(path)
    sums = plain.groupby(["state", "action"])["probability"].sum()
    assert np.allclose(sums, 1.0)
    meta = json.loads(pq.read_schema(path).metadata[METADATA_KEY])
    assert [2, 3] in meta["summary"]["untried_pairs"]


def test_table_rejects_bad_shapes() -> None:
    with pytest.raises(TableError, match=r"shape \(S, A, S\)"):
        TransitionTable(np.zeros((2, 8, 3), dtype=np.int64))
    with pytest.raises(TableError, match="no transition table at"):
        TransitionTable.read(Path("/nonexistent/dir"))


def test_cli_version_and_error_contract(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"metanav {__version__}"
    assert main(["--no-such-option"]) == 2
