"""Damaged input never reaches an internal error, a traceback, a hang or a multi-line error, and
every partial read accounts for its shortfall (issue 11): the mutant corpus of
:mod:`bench.bench_fuzz`, generated at test time (102 mutants here, 300 in the slow run)."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest

from bench.bench_fuzz import SOURCES, ingest_mutant, mutants, run_corpus, table, write_sources

#: What a damaged bag may give: all its poses, fewer with the shortfall accounted for (or, read
#: by the salvage scan of a bag whose index is lost, its lost stretches), or a one-line error.
ALLOWED = {"complete", "partial, accounted", "partial, index lost", "error (1 line)"}


@pytest.fixture(scope="module")
def sources(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    return write_sources(tmp_path_factory.mktemp("sources"))


def test_corpus_of_102_mutants(sources: dict[str, Path], tmp_path: Path) -> None:
    outcomes = []
    for mutant in mutants(sources, tmp_path, 102):
        salvage = (mutant.index // 9) % 2 == 1  # each source and kind in both modes
        out = tmp_path / f"out{mutant.index}"
        outcomes.append(ingest_mutant(mutant, out, salvage=salvage, cli=False))
    bad = [
        f"m{o.mutant.index} {o.mutant.source} {o.mutant.kind} ({o.mutant.detail}): {o.verdict}: "
        f"{o.stderr.strip()[-300:]}"
        for o in outcomes
        if o.verdict not in ALLOWED
    ]
    assert not bad, "\n".join(bad)
    verdicts = Counter(o.verdict for o in outcomes)
    # the corpus damages something: it is not all complete reads or all errors
    assert verdicts["error (1 line)"] > 10
    assert verdicts["partial, accounted"] + verdicts["partial, index lost"] > 5
    assert {o.mutant.source for o in outcomes} == set(SOURCES)


def test_a_damaged_bag_through_the_cli_gives_one_line(
    sources: dict[str, Path], tmp_path: Path
) -> None:
    (mutant,) = mutants(sources, tmp_path, 1)  # a truncated ROS 1 bag
    outcome = ingest_mutant(mutant, tmp_path / "out", salvage=False)
    assert outcome.verdict == "error (1 line)", outcome
    assert outcome.rc == 1
    assert outcome.stderr.startswith(f"error: {str(mutant.path)!r} is truncated or corrupt")


@pytest.mark.slow
def test_corpus_of_300_mutants_in_both_modes() -> None:
    outcomes = run_corpus(300)
    assert len(outcomes) == 600
    bad = [o for o in outcomes if o.verdict not in ALLOWED]
    assert not bad, table(outcomes)
