"""Benchmarks: ``make bench`` runs every ``bench/bench_*.py`` module's ``run()``.

Each module's ``run(quick: bool) -> dict`` measures one target (medians of several repetitions,
ratios against a baseline measured in the same run where the target is a ratio), prints a short
table and returns its figures; the runner writes them to ``bench/results/<name>.json``.
"""
