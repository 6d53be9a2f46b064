"""Damaged input: ``metanav ingest`` on mutants of three bags (issue 11, "Acceptance").

Three bags of :data:`POSES` nav_msgs/Odometry poses (20 Hz, header stamp = log time, the robot on
a circle) and a small std_msgs/String topic, written with rosbags: ROS 1 with lz4 chunks, ROS 2
sqlite3, ROS 2 mcap. Each mutant is a copy of one of them with its storage file truncated, some
bits flipped or a run of bytes zeroed (seeded: mutant ``i`` is the same on every machine). Each
is ingested through the CLI (:func:`metanav.cli.main`, in this process), without and with
``--salvage``, and classified:

- ``complete``: all poses written, nothing reported lost;
- ``partial, accounted``: fewer poses, and the provenance's ``dropped`` counts plus the lost
  messages of the pose topic in its ``reconciliation`` add up to the shortfall;
- ``partial, index lost``: fewer poses, read by the salvage scan of a bag whose index is lost
  (the count it should have is unknown), its lost stretches reported by time;
- ``partial, not accounted``: fewer poses, and they do not (``silent`` when nothing at all is
  reported);
- ``error (1 line)`` / ``error (2-3 lines)`` / ``error (> 3 lines)``: exit code 1;
- ``internal error``: exit code 2 (a bug in metanav); ``traceback``: an exception escaped
  :func:`main`; ``hang``: no answer within :data:`TIMEOUT_S`.

``python -m bench fuzz`` runs 300 mutants (``--quick``: 60) and prints the table; the unit run
(tests/pipeline/ingest/test_fuzz.py) uses the same corpus.
"""

from __future__ import annotations

import contextlib
import io
import math
import random
import shutil
import signal
import tempfile
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

#: Poses per source bag.
POSES = 3000
STEP_NS = 50_000_000
T0 = 1_700_000_000_000_000_000
ODOM = "nav_msgs/msg/Odometry"
STRING = "std_msgs/msg/String"
SOURCES = ("ros1-lz4", "ros2-sqlite3", "ros2-mcap")
KINDS = ("truncate", "flip", "zero")
#: Seconds after which a run counts as a hang.
TIMEOUT_S = 30

CLASSES = (
    "complete",
    "partial, accounted",
    "partial, index lost",
    "partial, not accounted",
    "partial, silent",
    "error (1 line)",
    "error (2-3 lines)",
    "error (> 3 lines)",
    "internal error",
    "traceback",
    "hang",
)


class Mutant(NamedTuple):
    """A damaged copy of a source bag: which source, how it was damaged."""

    index: int
    source: str
    kind: str
    detail: str
    path: Path


class Outcome(NamedTuple):
    """What one ingest of a mutant gave."""

    mutant: Mutant
    salvage: bool
    verdict: str
    rc: int | None
    poses: int
    stderr: str


def write_sources(folder: Path) -> dict[str, Path]:
    """The three source bags (see the module), in ``folder``."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    paths: dict[str, Path] = {}
    for source in SOURCES:
        ros1 = source.startswith("ros1")
        ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
        messages = list(_messages(ts, ros1))
        if ros1:
            path = folder / "odom_lz4.bag"
            writer1 = Writer1(path)
            writer1.set_compression(Writer1.CompressionFormat.LZ4)
            writer1.chunk_threshold = 256 * 1024  # several chunks: one can be lost alone
            with writer1:
                conns = {
                    topic: writer1.add_connection(topic, msgtype, typestore=ts)
                    for topic, msgtype in ((n, m) for n, m, _, _ in messages[:2])
                }
                for topic, msgtype, t, msg in messages:
                    writer1.write(conns[topic], t, ts.serialize_ros1(msg, msgtype))
        else:
            plugin = StoragePlugin.SQLITE3 if source == "ros2-sqlite3" else StoragePlugin.MCAP
            path = folder / source.replace("-", "_")
            with Writer2(path, version=9, storage_plugin=plugin) as writer2:
                conns = {
                    topic: writer2.add_connection(topic, msgtype, typestore=ts)
                    for topic, msgtype in ((n, m) for n, m, _, _ in messages[:2])
                }
                for topic, msgtype, t, msg in messages:
                    writer2.write(conns[topic], t, ts.serialize_cdr(msg, msgtype))
        paths[source] = path
    return paths


def _messages(ts: Any, ros1: bool) -> Iterator[tuple[str, str, int, Any]]:
    types = ts.types
    for i in range(POSES):
        t = T0 + i * STEP_NS
        angle = 2 * math.pi * i / POSES
        stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        header = (
            types["std_msgs/msg/Header"](seq=i, stamp=stamp, frame_id="odom")
            if ros1
            else types["std_msgs/msg/Header"](stamp=stamp, frame_id="odom")
        )
        point = types["geometry_msgs/msg/Point"](
            x=10 * math.cos(angle), y=10 * math.sin(angle), z=0.0
        )
        yaw = angle + math.pi / 2
        q = types["geometry_msgs/msg/Quaternion"](
            x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
        )
        cov = np.zeros(36)
        zero = types["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0)
        odom = types[ODOM](
            header=header,
            child_frame_id="base_footprint",
            pose=types["geometry_msgs/msg/PoseWithCovariance"](
                pose=types["geometry_msgs/msg/Pose"](position=point, orientation=q),
                covariance=cov,
            ),
            twist=types["geometry_msgs/msg/TwistWithCovariance"](
                twist=types["geometry_msgs/msg/Twist"](linear=zero, angular=zero), covariance=cov
            ),
        )
        yield "/odom", ODOM, t, odom
        if i % 20 == 0:
            yield "/status", STRING, t + 1, types[STRING](data=f"tick {i}")


def storage_file(bag: Path) -> Path:
    """The file that holds a bag's messages (a ROS 2 folder's one .db3 or .mcap)."""
    if bag.is_file():
        return bag
    (file,) = [p for p in bag.iterdir() if p.suffix in (".db3", ".mcap")]
    return file


def mutants(sources: dict[str, Path], folder: Path, count: int, seed: int = 0) -> list[Mutant]:
    """``count`` mutants of ``sources`` in ``folder``: mutant ``i`` damages source ``i % 3``
    by kind ``(i // 3) % 3``, at places drawn from ``seed`` and ``i``."""
    made = []
    for i in range(count):
        source = SOURCES[i % len(SOURCES)]
        kind = KINDS[(i // len(SOURCES)) % len(KINDS)]
        rng = random.Random(seed * 1_000_003 + i)
        original = sources[source]
        path = folder / f"m{i:04d}_{original.name}"
        if original.is_dir():
            shutil.copytree(original, path)
        else:
            shutil.copyfile(original, path)
        file = storage_file(path)
        data = bytearray(file.read_bytes())
        size = len(data)
        if kind == "truncate":
            cut = rng.randrange(16, size)
            del data[cut:]
            detail = f"cut at byte {cut} of {size}"
        elif kind == "flip":
            bits = rng.choice((1, 1, 2, 4, 8))
            spots = sorted(rng.randrange(16, size) for _ in range(bits))
            for at in spots:
                data[at] ^= 1 << rng.randrange(8)
            detail = f"{bits} bit(s) flipped at {spots}"
        else:
            length = rng.choice((16, 256, 4096, 65536))
            at = rng.randrange(16, size)
            data[at : at + length] = bytes(len(data[at : at + length]))
            detail = f"{length} bytes zeroed at {at}"
        file.write_bytes(bytes(data))
        made.append(Mutant(i, source, kind, detail, path))
    return made


class _TimeoutError(Exception):
    pass


def _alarm(signum: int, frame: Any) -> None:
    raise _TimeoutError


def ingest_mutant(mutant: Mutant, out: Path, *, salvage: bool, cli: bool = True) -> Outcome:
    """Ingest one mutant through the CLI (or, ``cli=False``, the library call, whose errors
    are judged by their message as the CLI prints it) and classify what it gave."""
    from metanav.cli import main
    from metanav.core.errors import MetanavError
    from metanav.pipeline.ingest.read import IngestOptions, ingest

    argv = ["ingest", str(mutant.path), "-o", str(out)]
    if salvage:
        argv.append("--salvage")
    err = io.StringIO()
    rc: int | None = None
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(TIMEOUT_S)
    try:
        with contextlib.redirect_stderr(err):
            if cli:
                rc = main(argv)
            else:
                try:
                    ingest([mutant.path], out, IngestOptions(salvage=salvage), progress=False)
                    rc = 0
                except MetanavError as error:
                    err.write(f"error: {error}\n")
                    rc = 1
                except Exception as error:  # what main() calls a bug
                    err.write(f"error: internal error {type(error).__name__}: {error}\n")
                    rc = 2
    except _TimeoutError:
        return Outcome(mutant, salvage, "hang", None, 0, err.getvalue())
    except BaseException as escaped:  # every escape is a finding
        text = f"{err.getvalue()}{type(escaped).__name__}: {escaped}"
        return Outcome(mutant, salvage, "traceback", None, 0, text)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    text = err.getvalue()
    if rc == 2:
        return Outcome(mutant, salvage, "internal error", rc, 0, text)
    if rc != 0:
        lines = len(text.strip().splitlines())
        verdict = (
            "error (1 line)"
            if lines <= 1
            else "error (2-3 lines)"
            if lines <= 3
            else "error (> 3 lines)"
        )
        return Outcome(mutant, salvage, verdict, rc, 0, text)
    return Outcome(mutant, salvage, *_judge_output(out), rc, text)


def _judge_output(out: Path) -> tuple[str, int]:
    import pyarrow.parquet as pq

    from metanav.core.provenance import METADATA_KEY, Provenance

    file = out / "poses.parquet"
    meta = pq.read_metadata(file).metadata or {}
    summary = Provenance.from_json(meta[METADATA_KEY]).summary
    poses = pq.read_metadata(file).num_rows
    shortfall = POSES - poses
    dropped = sum(int(v) for v in summary.get("dropped", {}).values())
    lost = sum(
        int(n)
        for entry in summary.get("reconciliation", [])
        if entry.get("topic") == "/odom"
        for n in entry.get("lost", {}).values()
    )
    reported = dropped or lost or summary.get("lost")
    unknown = any(
        e.get("topic") == "/odom" and e.get("indexed") is None
        for e in summary.get("reconciliation", [])
    )
    if shortfall == 0 and not reported:
        return "complete", poses
    if shortfall == dropped + lost and not unknown:
        return "partial, accounted", poses
    if unknown and summary.get("lost"):
        return "partial, index lost", poses
    return ("partial, not accounted" if reported else "partial, silent"), poses


def run_corpus(count: int, *, modes: tuple[bool, ...] = (False, True)) -> list[Outcome]:
    """Write the sources and ``count`` mutants in a temporary folder, ingest each in every mode."""
    outcomes = []
    with tempfile.TemporaryDirectory(prefix="metanav-fuzz-") as tmp:
        root = Path(tmp)
        (root / "src").mkdir()
        sources = write_sources(root / "src")
        for mutant in mutants(sources, root, count):
            for salvage in modes:
                out = root / "out" / f"{mutant.index}_{int(salvage)}"
                outcomes.append(ingest_mutant(mutant, out, salvage=salvage))
    return outcomes


def table(outcomes: list[Outcome]) -> str:
    """The classification table (markdown): rows are classes, columns source x mode."""
    columns = [(s, m) for m in (False, True) for s in SOURCES]
    counts = Counter((o.verdict, o.mutant.source, o.salvage) for o in outcomes)
    head = ["class", *(f"{s}{' salvage' if m else ''}" for s, m in columns), "all"]
    rows = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for verdict in CLASSES:
        cells = [counts[(verdict, s, m)] for s, m in columns]
        if sum(cells):
            rows.append("| " + " | ".join([verdict, *map(str, cells), str(sum(cells))]) + " |")
    return "\n".join(rows)


def run(quick: bool = False) -> dict[str, Any]:
    outcomes = run_corpus(60 if quick else 300)
    print(table(outcomes))
    shown: Counter[str] = Counter()
    for o in outcomes:
        if o.verdict in ("complete", "partial, accounted", "error (1 line)"):
            continue
        shown[o.verdict] += 1
        if shown[o.verdict] <= (10 if o.verdict.startswith("partial") else 1000):
            first = o.stderr.strip().splitlines()[-1:] if o.stderr.strip() else []
            print(
                f"  {o.verdict}: m{o.mutant.index} {o.mutant.source} {o.mutant.kind} "
                f"({o.mutant.detail}){' --salvage' if o.salvage else ''}: {first}"
            )
    by_class = Counter(o.verdict for o in outcomes)
    return {"mutants": len(outcomes) // 2, "runs": len(outcomes), "classes": dict(by_class)}
