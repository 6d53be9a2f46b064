"""Kills at random moments of every command that writes a folder (issue 26).

``python -m bench kills`` runs each command once to completion (the old result), then again with
other parameters (so that its files differ), killed at a random moment of its run: SIGKILL and
SIGINT at times drawn uniformly over the command's measured duration, and a file-size limit
(``ulimit -f``) at several sizes. After each, it checks:

- **whole**: the output folder is the old result byte for byte (the same folder, every file
  unchanged), or a complete new one (another folder, swapped in: every file of a result there,
  each Parquet readable). A sweep's ``points/`` are its resumable store and grow during the run:
  for a sweep the three result files are checked, all old or all new;
- **no orphan**: no process of the command's session is alive 3 s after the kill;
- **next run**: the same command, run again without a limit, succeeds and leaves a complete
  result and no staging folder.

The counts are printed and written to ``bench/results/bench_kills.json``. ``--quick``: fewer
kills per command; ``KILLS=transitions,gap`` (the environment): those commands alone. Minutes: the
commands run on small inputs (the sample bag, short trials).
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import random
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[1]
METANAV = Path(sys.executable).with_name("metanav")
BAG = ROOT / "data" / "sample_explore.bag"
TRUTH = ROOT / "data" / "sample_explore.truth"
REAL = ROOT / "data" / "real-arena" / "realistic"
REAL_TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"


@dataclass
class Command:
    """A command that writes ``out``: its two variants, and what a complete result holds."""

    name: str
    old: Callable[[Path], list[str]]
    new: Callable[[Path], list[str]]
    complete: Callable[[Path], bool]
    results: Sequence[str] | None = None  # the files checked all old or all new (a sweep's)


@dataclass
class Tally:
    kills: int = 0
    whole_old: int = 0
    whole_new: int = 0
    mixed: list[str] = field(default_factory=list)
    orphans: int = 0
    next_failed: list[str] = field(default_factory=list)


def _snapshot(folder: Path, only: Sequence[str] | None = None) -> dict[str, str]:
    """Every file under ``folder`` (or the named entries only), by its sha256."""
    found: dict[str, str] = {}
    if not folder.exists():
        return found
    roots = [folder / n for n in only] if only is not None else [folder]
    for root in roots:
        files = [root] if root.is_file() else sorted(p for p in root.rglob("*") if p.is_file())
        for path in files:
            found[str(path.relative_to(folder))] = hashlib.sha256(path.read_bytes()).hexdigest()
    return found


def _parquets_read(folder: Path) -> bool:
    try:
        for path in folder.rglob("*.parquet"):
            if path.is_file():
                pq.read_metadata(path)
    except Exception:
        return False
    return True


def _has(*names: str) -> Callable[[Path], bool]:
    def complete(folder: Path) -> bool:
        return all((folder / n).exists() for n in names) and _parquets_read(folder)

    return complete


def _run(
    argv: list[str], *, limit: int | None = None, timeout: float = 600
) -> tuple[int, float, str]:
    def limited() -> None:
        if limit is not None:
            resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit))

    started = time.perf_counter()
    done = subprocess.run([str(METANAV), *argv], capture_output=True, text=True, timeout=timeout,
                          preexec_fn=limited, check=False)  # fmt: skip
    last = (done.stderr.strip().splitlines() or [""])[-1]
    return done.returncode, time.perf_counter() - started, last


def _alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _killed_run(argv: list[str], after: float, sig: int) -> bool:
    """Run ``argv`` in a session of its own, send ``sig`` after ``after`` s; True if any process
    of the session is still alive 3 s after (an orphan), which is then killed."""
    child = subprocess.Popen([str(METANAV), *argv], stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL, start_new_session=True)  # fmt: skip
    with contextlib.suppress(subprocess.TimeoutExpired):
        child.wait(timeout=after)
    if child.poll() is None:
        with contextlib.suppress(ProcessLookupError):
            child.send_signal(sig)  # the command itself: its workers must follow on their own
        with contextlib.suppress(subprocess.TimeoutExpired):
            child.wait(timeout=60)
    if child.poll() is None:
        child.kill()
        child.wait()
    time.sleep(3)
    orphan = _alive(child.pid)
    if orphan:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.pid, signal.SIGKILL)
    return orphan


def _judge(
    cmd: Command, out: Path, before: tuple[int, dict[str, str]], tally: Tally, what: str
) -> None:
    old_inode, old = before
    tally.kills += 1
    now = _snapshot(out, cmd.results)
    if cmd.results is not None:  # a sweep: the three results all old or all new
        same = [now.get(n) == old.get(n) for n in cmd.results]
        if all(same):
            tally.whole_old += 1
        elif not any(same) and cmd.complete(out):
            tally.whole_new += 1
        else:
            tally.mixed.append(what)
        return
    inode = out.stat().st_ino if out.exists() else -1
    if inode == old_inode and now == old:
        tally.whole_old += 1
    elif inode != old_inode and cmd.complete(out):
        tally.whole_new += 1
    else:
        tally.mixed.append(what)


def _check(cmd: Command, work: Path, kills: int, limits: Sequence[int], seed: int) -> Tally:
    rng = random.Random(seed)
    out = work / cmd.name
    code, _, said = _run(cmd.old(out))
    if code != 0:
        raise SystemExit(f"{cmd.name}: the first run failed ({code}: {said})")
    code, seconds, _ = _run(cmd.new(work / f"{cmd.name}-timing"))
    shutil.rmtree(work / f"{cmd.name}-timing", ignore_errors=True)
    tally = Tally()
    moments = [(signal.SIGKILL, rng.uniform(0.05, 1.0) * seconds) for _ in range(kills)]
    moments += [(signal.SIGINT, rng.uniform(0.05, 1.0) * seconds) for _ in range(kills // 2)]
    for sig, after in moments:
        before = out.stat().st_ino, _snapshot(out, cmd.results)
        tally.orphans += _killed_run(cmd.new(out), after, sig)
        what = f"{signal.Signals(sig).name} at {after:.1f} s"
        _judge(cmd, out, before, tally, what)
        _next_run(cmd, out, tally, what)
    for limit in limits:
        before = out.stat().st_ino, _snapshot(out, cmd.results)
        _run(cmd.new(out), limit=limit)
        what = f"ulimit -f {limit // 1024} KiB"
        _judge(cmd, out, before, tally, what)
        _next_run(cmd, out, tally, what)
    return tally


def _next_run(cmd: Command, out: Path, tally: Tally, what: str) -> None:
    code, _, said = _run(cmd.old(out))
    staging = list(out.parent.glob(f".{out.name}.*.staging"))
    if code != 0 or not cmd.complete(out) or staging:
        tally.next_failed.append(f"{what}: exit {code}, staging {len(staging)}: {said}")


def _commands(work: Path) -> list[Command]:
    table = work / "setup-table"
    trial_bags = work / "setup-trial-bags"
    trials = work / "setup-trials"
    rep = work / "setup-rep"

    def transitions(spacing: str) -> Callable[[Path], list[str]]:
        return lambda out: ["transitions", str(BAG), "--spacing", spacing, "-o", str(out)]

    def replicate(seed: str) -> Callable[[Path], list[str]]:
        return lambda out: ["replicate", str(REAL), "--task", str(REAL_TASK), "--agents",
                            "MB,MC-EC", "--runs", "8", "--cost", "ops", "--seed", seed,
                            "-o", str(out)]  # fmt: skip

    def synth(seed: str) -> Callable[[Path], list[str]]:
        return lambda out: ["synth", "trials", "--map", str(table / "states.parquet"), "--trials",
                            "2", "--steps", "300", "--cost", "ops", "--seed", seed,
                            "-o", str(out)]  # fmt: skip

    def read_trials(seed: str) -> Callable[[Path], list[str]]:
        bags = sorted(str(p) for p in trial_bags.glob("trial_*"))
        return lambda out: ["trials", *bags, "--map", str(table / "states.parquet"),
                            "--seed", seed, "-o", str(out)]  # fmt: skip

    def gap(resamples: str) -> Callable[[Path], list[str]]:
        return lambda out: ["gap", "--trials", str(trials), "--sim", str(rep), "--table",
                            str(table), "--resamples", resamples, "--folds", "0",
                            "-o", str(out)]  # fmt: skip

    def sweep(runs: str) -> Callable[[Path], list[str]]:
        return lambda out: ["sweep", str(REAL), "--task", str(REAL_TASK), "--agents", "MC-EC",
                            "--param", "MC-EC:mc.eta=1,7", "--runs", runs, "--cost", "ops",
                            "-o", str(out)]  # fmt: skip

    return [
        Command("transitions", transitions("0.7"), transitions("0.9"),
                _has("states.parquet", "steps.parquet", "transitions.parquet", "model.parquet")),
        Command("replicate", replicate("0"), replicate("1"),
                _has("traces.parquet", "summary.json", "summary.md", "figures")),
        Command("synth-trials", synth("0"), synth("1"), _has("task.toml", "trials.json")),
        Command("trials", read_trials("0"), read_trials("1"), _has("trials.parquet")),
        Command("gap", gap("2000"), gap("3000"), _has("report.md", "metrics.json")),
        Command("sweep", sweep("2"), sweep("3"), _has("sweep.parquet", "front.parquet",
                                                       "pareto.png"),
                results=("sweep.parquet", "front.parquet", "pareto.png")),
    ]  # fmt: skip


def _setup(work: Path) -> None:
    """The inputs of the gap and the trials: a table, two short trials, a replication."""
    table, bags = work / "setup-table", work / "setup-trial-bags"
    states = str(table / "states.parquet")
    for given in (
        ["transitions", str(BAG), "--map", str(TRUTH / "centres.parquet"), "-o", str(table)],
        ["synth", "trials", "--map", states, "--trials", "2", "--steps", "300", "--cost", "ops",
         "-o", str(bags)],
        None,  # the trials, once their bags exist
        ["replicate", str(table), "--task", str(bags / "task.toml"), "--agents", "MC-EC",
         "--runs", "20", "--cost", "ops", "--no-figures", "-o", str(work / "setup-rep")],
    ):  # fmt: skip
        found = sorted(str(p) for p in bags.glob("trial_*"))
        argv = given or ["trials", *found, "--map", states, "-o", str(work / "setup-trials")]
        code, _, said = _run(argv)
        if code != 0:
            raise SystemExit(f"set-up failed: metanav {' '.join(argv)} ({code}: {said})")


def run(quick: bool = False) -> dict[str, Any]:
    kills = 4 if quick else 12
    limits = [64 * 1024, 1024 * 1024] if quick else [16 * 1024, 256 * 1024, 4 * 1024 * 1024]
    figures: dict[str, Any] = {}
    with tempfile.TemporaryDirectory(prefix="metanav-kills-") as tmp:
        work = Path(tmp)
        _setup(work)
        only = os.environ.get("KILLS", "")  # KILLS=transitions,gap: those commands alone
        for n, cmd in enumerate(_commands(work)):
            if only and cmd.name not in only.split(","):
                continue
            tally = _check(cmd, work, kills, limits, seed=n)
            figures[cmd.name] = {
                "kills": tally.kills, "whole_old": tally.whole_old, "whole_new": tally.whole_new,
                "mixed": tally.mixed, "orphans": tally.orphans, "next_failed": tally.next_failed,
            }  # fmt: skip
            print(f"   {cmd.name:12s} {tally.kills} kills: old {tally.whole_old}, new "
                  f"{tally.whole_new}, mixed {len(tally.mixed)} {tally.mixed or ''}; orphans "
                  f"{tally.orphans}; next run failed {len(tally.next_failed)} "
                  f"{tally.next_failed or ''}", flush=True)  # fmt: skip
    return figures
