"""`metanav transitions|map|estimate`, and stage 2 against the robot stand-in's ground truth.

The ground-truth checks use stand-in explorations of 2 hours (recorded once per module) at the
stand-in's own spacing. To check the segmentation apart from the map, the recording is mapped
onto the stand-in's own centres with ``--map``. The map is checked on its own, twice: against a
robot whose map was built as the paper's was (``--robot-map incremental``: a new centre wherever
it stands farther than the spacing from every centre), which the default map must find again;
and against the stand-in's default centres, laid widest-first over the whole arena before the
run, which no map built from 2 hours of poses can know all of.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest

from metanav.cli import main
from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance, read_provenance
from metanav.core.schemas import EVENTS, POSES, STATES, TRANSITIONS
from metanav.pipeline.ingest.read import IngestOptions, ingest
from metanav.standin.explore import ExploreConfig, synth_explore

SECOND = 1_000_000_000


class Exploration(NamedTuple):
    bag: Path
    truth: Path
    poses: Path
    events: Path
    no_actions: Path
    spacing: float


@pytest.fixture(scope="module")
def exploration(tmp_path_factory: pytest.TempPathFactory) -> Exploration:
    root = tmp_path_factory.mktemp("standin")
    made = synth_explore(
        root / "explore.bag", ExploreConfig(hours=2.0, seed=7), show_progress=False
    )
    ingest([made.bag], root / "ingested", IngestOptions(), progress=False)
    events = root / "ingested" / "events.parquet"
    # the same recording with its action topic removed
    table = pq.read_table(events)
    no_actions = root / "no_actions.parquet"
    provenance = read_provenance(events, EVENTS.name, EVENTS.version)
    write_parquet_atomic(
        table.filter(pc.not_equal(table["kind"], "action")), no_actions, provenance
    )
    spacing = float(json.loads((made.truth / "truth.json").read_text())["spacing"])
    return Exploration(
        made.bag, made.truth, root / "ingested" / "poses.parquet", events, no_actions, spacing
    )


def _estimate(x: Exploration, out: Path, events: Path, *extra: str) -> pd.DataFrame:
    argv = ["estimate", "--poses", str(x.poses), "--events", str(events), "-o", str(out)]
    assert main([*argv, "--map", str(x.truth / "centres.parquet"), *extra]) == 0
    return pq.read_table(out / "steps.parquet").to_pandas()


def test_recorded_actions_recover_the_standin_steps(
    exploration: Exploration, tmp_path: Path
) -> None:
    truth = pq.read_table(exploration.truth / "steps.parquet").to_pandas()
    steps = _estimate(exploration, tmp_path, exploration.events)
    assert len(truth) > 700 and (steps["action_source"] == "recorded").all()
    both = truth.merge(steps, on="t_start", how="left", suffixes=("", "_got"))
    same = (
        (both["state"] == both["state_got"])
        & (both["action"] == both["action_got"])
        & (both["next_state"] == both["next_state_got"])
    )
    recovered = float(same.mean())
    print(f"\nrecovered {same.sum()} of {len(truth)} stand-in steps (s, a, s'): {recovered:.3f}")
    assert recovered >= 0.95
    assert float((both["bumped"] == both["bumped_got"]).mean()) >= 0.95
    # the robot's own labels are kept beside the map's (here the same map, so they agree)
    assert float((both["robot_state_got"] == both["state"]).mean()) >= 0.99


def test_inferred_actions_agree_with_the_recorded_ones(
    exploration: Exploration, tmp_path: Path
) -> None:
    recorded = _estimate(exploration, tmp_path / "recorded", exploration.events)
    inferred = _estimate(exploration, tmp_path / "inferred", exploration.no_actions)
    assert (inferred["action_source"] == "inferred").all()
    matched = pd.merge_asof(
        recorded.sort_values("t_start"),
        inferred[["t_start", "action", "state", "next_state"]]
        .rename(columns={"t_start": "t_inferred"})
        .sort_values("t_inferred"),
        left_on="t_start",
        right_on="t_inferred",
        direction="nearest",
        tolerance=SECOND,
        suffixes=("", "_inferred"),
    )
    agree = float((matched["action"] == matched["action_inferred"]).mean())
    print(f"\ninferred {len(inferred)} actions for {len(recorded)} recorded; agree {agree:.3f}")
    assert abs(len(inferred) - len(recorded)) <= 0.02 * len(recorded)
    assert agree >= 0.90
    # --infer-actions on the full events does the same as removing the topic
    again = _estimate(exploration, tmp_path / "again", exploration.events, "--infer-actions")
    assert again["action"].tolist() == inferred["action"].tolist()


@pytest.fixture(scope="module")
def grown(tmp_path_factory: pytest.TempPathFactory) -> Exploration:
    """Two hours of a robot that built its own map as it explored, as the paper's robot did."""
    root = tmp_path_factory.mktemp("grown")
    config = ExploreConfig(hours=2.0, seed=7, robot_map="incremental")
    made = synth_explore(root / "explore.bag", config, show_progress=False)
    ingest([made.bag], root / "ingested", IngestOptions(), progress=False)
    spacing = float(json.loads((made.truth / "truth.json").read_text())["spacing"])
    ingested = root / "ingested"
    events = ingested / "events.parquet"
    return Exploration(made.bag, made.truth, ingested / "poses.parquet", events, events, spacing)


def test_the_default_map_finds_the_robots_own_map_again(grown: Exploration, tmp_path: Path) -> None:
    argv = ["map", str(grown.poses), "-o", str(tmp_path), "--spacing", str(grown.spacing)]
    assert main(argv) == 0
    ours = pq.read_table(tmp_path / "states.parquet").to_pandas()[["x", "y"]].to_numpy()
    theirs = pq.read_table(grown.truth / "centres.parquet").to_pandas()[["x", "y"]].to_numpy()
    gap = np.hypot(*(theirs[:, None] - ours[None]).transpose(2, 0, 1))
    print(
        f"\nrobot's map {len(theirs)} states, ours {len(ours)}; nearest map centre of each of "
        f"the robot's: max {gap.min(axis=1).max() * 100:.1f} cm"
    )
    assert len(theirs) >= 15  # 2 hours reach about half of the arena (seed 7: 22 states)
    # the criterion: every stand-in centre has a map centre within 0.5 x spacing
    assert gap.min(axis=1).max() <= 0.5 * grown.spacing
    # and more: the same states, numbered alike, a localisation error apart (seed 7: 1.0 cm;
    # the bag's tf chain is the true pose within 7.2 mm)
    assert len(ours) == len(theirs)
    assert (gap.argmin(axis=1) == np.arange(len(theirs))).all()
    assert gap.min(axis=1).max() <= 0.02


def test_the_robots_labels_are_compared_and_the_band_widens(
    grown: Exploration, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["estimate", "--poses", str(grown.poses), "--events", str(grown.events)]
    argv += ["--spacing", str(grown.spacing)]
    found = {}
    for band in ("0.003", "0.01"):
        out = tmp_path / band
        assert main([*argv, "-o", str(out), "--boundary-band", band]) == 0
        provenance = read_provenance(out / "steps.parquet", "steps", 1)
        assert provenance.parameters["segment"]["band"] == float(band)
        found[band] = provenance.summary
    printed = capsys.readouterr().err  # the summary goes to stderr, as progress does
    assert re.search(
        r"robot's own labels: 22 states over \d+ decisions; the map's state is", printed
    )
    narrow, wide = found["0.003"], found["0.01"]
    # the map is the robot's (same numbering): pairing the labels changes nothing
    assert narrow["robot_labels"]["same"] == narrow["robot_labels"]["matched"] >= 0.8
    # a stop up to 1 cm short of a boundary ahead now counts as crossed, as the robot saw it
    assert wide["boundary_stops"] > narrow["boundary_stops"]
    assert wide["robot_labels"]["same"] > narrow["robot_labels"]["same"]
    print(
        f"\nlabels agree: band 3 mm {narrow['robot_labels']['same']:.3f}, 1 cm "
        f"{wide['robot_labels']['same']:.3f}"
    )


def test_map_at_the_standin_spacing(exploration: Exploration, tmp_path: Path) -> None:
    argv = [
        "map",
        str(exploration.poses),
        "-o",
        str(tmp_path),
        "--spacing",
        str(exploration.spacing),
    ]
    assert main(argv) == 0
    ours = pq.read_table(tmp_path / "states.parquet").to_pandas()[["x", "y"]].to_numpy()
    theirs = pq.read_table(exploration.truth / "centres.parquet").to_pandas()[["x", "y"]]
    theirs = theirs.to_numpy()
    poses = pq.read_table(exploration.poses, columns=["x", "y"]).to_pandas().to_numpy()[::20]
    # stand-in centres the robot passed over (a pose within 5 cm)
    passed = np.min(np.hypot(*(theirs[:, None] - poses[None]).transpose(2, 0, 1)), axis=1) < 0.05
    gap = np.min(np.hypot(*(theirs[:, None] - ours[None]).transpose(2, 0, 1)), axis=1)
    gap = gap[passed] / exploration.spacing
    print(
        f"\n{len(ours)} map states; {passed.sum()} stand-in centres passed over; nearest map "
        f"centre / spacing: median {np.median(gap):.2f}, max {gap.max():.2f}, "
        f"within 0.5: {(gap <= 0.5).mean():.2f}"
    )
    assert passed.sum() >= 10
    assert gap.max() <= 1.0 + 0.05 / exploration.spacing  # every visited point within d


def test_even_map_at_the_standin_spacing(exploration: Exploration, tmp_path: Path) -> None:
    spacing = str(exploration.spacing)
    argv = ["map", str(exploration.poses), "--method", "even", "--spacing", spacing, "-o"]
    assert main([*argv, str(tmp_path / "a")]) == 0
    assert main([*argv, str(tmp_path / "b")]) == 0
    ours = pq.read_table(tmp_path / "a" / "states.parquet").to_pandas()[["x", "y"]].to_numpy()
    again = pq.read_table(tmp_path / "b" / "states.parquet").to_pandas()[["x", "y"]].to_numpy()
    np.testing.assert_array_equal(ours, again)  # deterministic
    params = read_provenance(tmp_path / "a" / "states.parquet", STATES.name, 1).parameters
    assert (params["method"], params["spacing"], params["cell"]) == ("even", 0.75, 0.02)
    theirs = pq.read_table(exploration.truth / "centres.parquet").to_pandas()[["x", "y"]]
    theirs = theirs.to_numpy()
    poses = pq.read_table(exploration.poses, columns=["x", "y"]).to_pandas().to_numpy()[::20]
    passed = np.min(np.hypot(*(theirs[:, None] - poses[None]).transpose(2, 0, 1)), axis=1) < 0.05
    gap = np.min(np.hypot(*(theirs[:, None] - ours[None]).transpose(2, 0, 1)), axis=1)
    gap = gap[passed] / exploration.spacing
    within = float((gap <= 0.5).mean())
    print(
        f"\neven map: {len(ours)} states; {passed.sum()} stand-in centres passed over; nearest "
        f"map centre / spacing: median {np.median(gap):.2f}, max {gap.max():.2f}, "
        f"within 0.5: {within:.2f}"
    )
    # Against centres laid over the whole arena before the run, a map of the poses cannot have
    # them all: in 2 hours the robot passes over 11-20 of the 38 (seed 7: 11 of 13 passed-over
    # centres within 0.5 x spacing, max 0.78; seeds 11 and 3: 0.88 and 0.70), and even in 13
    # hours the widest-first order over the explored space differs near walls and corners
    # (seeds 3, 5, 7, 9, 11: 82-97 % of all 38). What holds:
    assert passed.sum() >= 10
    assert within >= 0.8
    assert gap.max() <= 1.0 + 0.05 / exploration.spacing  # every visited point within d


class Short(NamedTuple):
    bag: Path
    out: Path


@pytest.fixture(scope="module")
def short(tmp_path_factory: pytest.TempPathFactory) -> Short:
    root = tmp_path_factory.mktemp("short")
    made = synth_explore(root / "short.bag", ExploreConfig(hours=0.2, seed=3), show_progress=False)
    return Short(made.bag, root / "out")


def _split(bag: Path, first: Path, second: Path, *, at_ns: int | None = None) -> None:
    """The recording as two bags: before and from ``at_ns`` (``rosbag record --split``), or,
    without it, /tf in one and every other topic in the other (two recorders at once)."""
    from rosbags.rosbag1 import Reader, Writer

    with Reader(bag) as reader, Writer(first) as one, Writer(second) as two:
        out = {}
        for c in reader.connections:
            for writer in (one, two):
                out[c.id, id(writer)] = writer.add_connection(
                    c.topic,
                    c.msgtype,
                    msgdef=c.msgdef.data,
                    md5sum=c.digest,
                    callerid=c.ext.callerid,
                )
        for c, t, raw in reader.messages():
            later = t >= at_ns if at_ns is not None else c.topic != "/tf"
            writer = two if later else one
            writer.write(out[c.id, id(writer)], t, raw)


def test_a_recording_split_in_time_is_segmented_as_one(short: Short, tmp_path: Path) -> None:
    from rosbags.rosbag1 import Reader

    with Reader(short.bag) as reader:
        middle = (reader.start_time + reader.end_time) // 2
    first, second = tmp_path / "part_0.bag", tmp_path / "part_1.bag"
    _split(short.bag, first, second, at_ns=middle)
    assert main(["transitions", str(short.bag), "-o", str(tmp_path / "one")]) == 0
    assert main(["transitions", str(second), str(first), "-o", str(tmp_path / "two")]) == 0
    one = pq.read_table(tmp_path / "one" / "steps.parquet").to_pandas()
    two = pq.read_table(tmp_path / "two" / "steps.parquet").to_pandas()
    columns = [c for c in one.columns if c != "bag"]
    # the same actions, the one across the split too
    pd.testing.assert_frame_equal(one[columns], two[columns])
    assert set(two["bag"]) == {f"{first}+{second}"}


def test_topics_split_over_bags_recorded_at_once_are_one_session(
    short: Short, tmp_path: Path
) -> None:
    tf_bag, rest_bag = tmp_path / "tf.bag", tmp_path / "rest.bag"
    _split(short.bag, tf_bag, rest_bag)
    assert main(["transitions", str(short.bag), "-o", str(tmp_path / "one")]) == 0
    assert main(["transitions", str(tf_bag), str(rest_bag), "-o", str(tmp_path / "two")]) == 0
    one = pq.read_table(tmp_path / "one" / "steps.parquet").to_pandas()
    two = pq.read_table(tmp_path / "two" / "steps.parquet").to_pandas()
    # the poses of one bag meet the actions, bumps and labels of the other: nothing inferred
    assert (two["action_source"] == "recorded").all()
    assert set(two["bag"]) == {f"{tf_bag}+{rest_bag}"}
    columns = [c for c in one.columns if c != "bag"]
    pd.testing.assert_frame_equal(one[columns], two[columns])
    sessions = read_provenance(tmp_path / "two" / "poses.parquet", POSES.name, 1).summary
    assert sessions["sessions"] == [[str(tf_bag), str(rest_bag)]]


def test_transitions_writes_five_plain_tables_and_the_model(
    short: Short, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["transitions", str(short.bag), "-o", str(short.out)]) == 0
    err = capsys.readouterr().err
    names = sorted(p.name for p in short.out.iterdir())
    assert names == [
        "events.parquet",
        "model.parquet",  # first order by default: the table itself, as a model
        "poses.parquet",
        "scores.json",
        "states.parquet",
        "steps.parquet",
        "transitions.parquet",
    ]
    for line in ("states: ", "steps: ", "transitions: ", "pairs never tried: "):
        assert line in err
    assert "actions completed: all recorded" in err
    # plain Parquet: pandas reads every table without metanav
    table = pd.read_parquet(short.out / "transitions.parquet")
    assert list(table.columns) == ["state", "action", "next_state", "count", "probability"]
    sums = table.groupby(["state", "action"])["probability"].sum().to_numpy()
    np.testing.assert_allclose(sums, 1.0)
    steps = pd.read_parquet(short.out / "steps.parquet")
    assert table["count"].sum() == len(steps) > 0
    assert pd.read_parquet(short.out / "states.parquet")["samples"].sum() == len(
        pd.read_parquet(short.out / "poses.parquet")
    )
    meta = read_provenance(short.out / "transitions.parquet", TRANSITIONS.name, 1)
    # the bag, then the files beside it that it was made with, by their bare names
    assert [i.path for i in meta.inputs][1:] == ["states.parquet", "steps.parquet"]
    assert Path(meta.inputs[0].path).name == "short.bag"
    assert meta.parameters["ingest"]["action_topic"] == "/decision/action"
    assert meta.parameters["spacing"] == 0.7


def test_a_reused_map_is_an_input_and_the_unused_options_are_not_recorded(
    short: Short, tmp_path: Path
) -> None:
    first, second = tmp_path / "first", tmp_path / "second"
    assert main(["transitions", str(short.bag), "-o", str(first), "--method", "grid"]) == 0
    reused = first / "states.parquet"
    assert main(["transitions", str(short.bag), "-o", str(second), "--map", str(reused)]) == 0
    for name in ("states", "steps", "transitions"):
        meta = read_provenance(second / f"{name}.parquet", name, 1)
        recorded = [Path(i.path).name for i in meta.inputs if Path(i.path).name != i.path]
        assert recorded == ["short.bag", "states.parquet"]  # the bag and the reused map
        assert meta.parameters["map_path"] == str(reused)
    steps_meta = read_provenance(second / "steps.parquet", "steps", 1)
    assert "spacing" not in steps_meta.parameters and "method" not in steps_meta.parameters
    # the map's own file says how it was made
    states_meta = read_provenance(second / "states.parquet", "states", 1)
    assert states_meta.parameters["method"] == "grid"


def test_a_failing_transitions_run_leaves_nothing(
    short: Short, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    assert main(["transitions", str(short.bag), "-o", str(out), "--spacing", "0"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: --spacing 0.0 must be a positive distance in metres (the def")
    assert not out.exists()  # checked before the ingest; not even the folder is left


def _poses_file(
    path: Path, frame: str = "map", version: int = POSES.version, still: bool = False
) -> Path:
    n = 50
    table = pa.table(
        {
            "t": np.arange(n, dtype=np.int64) * SECOND // 10,
            "x": np.zeros(n) if still else np.linspace(0.0, 3.0, n),
            "y": np.zeros(n),
            "yaw": np.zeros(n),
            "frame": [frame] * n,
            "bag": ["a.bag"] * n,
            "topic": ["/odom"] * n,
        },
        schema=POSES.arrow,
    )
    write_parquet_atomic(table, path, Provenance(POSES.name, version))
    return path


@pytest.mark.parametrize(
    ("setup", "message"),
    [
        ("version", r"has poses schema version 2, newer than the 1 this metanav .* knows"),
        ("old version", r"has poses schema version 0, older than the 1 this metanav .* reads"),
        ("spacing", r"^error: --spacing -1.0 must be a positive distance in metres \(the def"),
        ("infer by", r"^error: --infer-by 'x' must be one of auto, pauses, state-changes$"),
        ("band", r"^error: --boundary-band -1.0 must be a number >= 0$"),
        ("foreign events", r"are of 'b.bag', the poses of 'a.bag'; give the events.parquet of"),
        ("frame", r"the map is in frame 'map' but the poses of .* are in 'odom'; ingest"),
        ("empty", r"has no states; build one with `metanav map POSES -o DIR`"),
        ("kmeans", r"^error: --method 'kmeans' needs --states K \(the number of states to make"),
        ("no action", r"no completed action in the recording"),
    ],
)
def test_bad_input_is_one_line(
    setup: str, message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    poses = _poses_file(tmp_path / "poses.parquet")
    assert main(["map", str(poses), "-o", str(tmp_path / "map"), "--spacing", "0.5"]) == 0
    capsys.readouterr()
    map_path = tmp_path / "map" / "states.parquet"
    argv = ["estimate", "--poses", str(poses), "-o", str(tmp_path / "out"), "--map", str(map_path)]
    if setup == "version":
        argv[2] = str(_poses_file(tmp_path / "new.parquet", version=2))
    elif setup == "old version":
        argv[2] = str(_poses_file(tmp_path / "old.parquet", version=0))
    elif setup == "spacing":  # refused even where a reused map makes it moot
        argv += ["--spacing", "-1"]
    elif setup == "infer by":  # SegmentOptions(infer_by='x'): the flag the user typed
        argv += ["--infer-by", "x"]
    elif setup == "band":  # SegmentOptions(band=-1.0): a flag of another name
        argv += ["--boundary-band", "-1"]
    elif setup == "foreign events":
        events = pa.table(
            {"t": [0], "kind": ["action"], "value": [0.0], "bag": ["b.bag"], "topic": ["/a"]},
            schema=EVENTS.arrow,
        )
        write_parquet_atomic(events, tmp_path / "events.parquet", Provenance(EVENTS.name, 1))
        argv += ["--events", str(tmp_path / "events.parquet")]
    elif setup == "frame":
        argv[2] = str(_poses_file(tmp_path / "odom.parquet", frame="odom"))
    elif setup == "empty":
        empty = pa.table({"state": [], "x": [], "y": [], "samples": []}, schema=STATES.arrow)
        write_parquet_atomic(empty, map_path, Provenance(STATES.name, STATES.version))
    elif setup == "kmeans":
        argv = ["map", str(poses), "-o", str(tmp_path / "k"), "--method", "kmeans"]
    elif setup == "no action":  # the robot never moves, and no action was recorded
        argv[2] = str(_poses_file(tmp_path / "still.parquet", still=True))
    assert main(argv) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1
    assert re.search(message, err), err
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


def test_a_failed_run_leaves_the_folder_whole_and_a_second_run_is_refused(
    short: Short,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "t"
    assert main(["transitions", str(short.bag), "-o", str(out), "--method", "grid"]) == 0
    before = _contents(out)
    capsys.readouterr()

    # the last file fails after the others are made: nothing of the new run shows
    from metanav.pipeline.transitions import choose

    def broken(*args: object, **kwargs: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(choose, "build_model", broken)
    assert main(["transitions", str(short.bag), "-o", str(out)]) == 1
    assert capsys.readouterr().err.endswith(
        "error: the disk is full: free some space or write elsewhere\n"
    )
    assert _contents(out) == before
    assert list(tmp_path.glob(".t.*.staging")) == []
    monkeypatch.undo()

    # a run holding the folder: a second one is refused in one line, the folder untouched
    from metanav.core.outfolder import folder_lock

    capsys.readouterr()
    with folder_lock(out.absolute()):
        assert main(["transitions", str(short.bag), "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: the output folder") and "is in use by another run" in err
    assert _contents(out) == before

    # a folder of the user's own files is not replaced
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep me")
    assert main(["transitions", str(short.bag), "-o", str(mine)]) == 1
    assert "holds 'notes.txt', which this run does not make" in capsys.readouterr().err
    assert (mine / "notes.txt").read_text() == "keep me"


def test_a_folder_mixing_two_runs_is_refused_by_its_reader(
    short: Short, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from metanav.core.errors import TableError
    from metanav.core.table import TransitionTable

    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["transitions", str(short.bag), "-o", str(one), "--method", "grid"]) == 0
    assert main(["transitions", str(short.bag), "-o", str(two), "--spacing", "0.9"]) == 0
    TransitionTable.read(one)  # whole: read
    (one / "states.parquet").write_bytes((two / "states.parquet").read_bytes())
    with pytest.raises(TableError, match=r"made with another states.parquet than the one beside"):
        TransitionTable.read(one)
    # the table alone, copied elsewhere, is still a table
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "transitions.parquet").write_bytes((one / "transitions.parquet").read_bytes())
    assert TransitionTable.read(alone).n_states > 0


def test_a_spacing_that_would_make_too_many_states_is_refused_with_the_one_that_fits(
    short: Short,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from metanav.pipeline.transitions import estimate

    # a machine of 1 GiB: sqrt(2^29 / (4 x 8 x 8)) = 1448 states at most
    monkeypatch.setattr(estimate, "machine_memory", lambda: 2**30)
    out = tmp_path / "t"
    assert main(["transitions", str(short.bag), "--spacing", "1e-6", "-o", str(out)]) == 1
    err = capsys.readouterr().err
    # at a micrometre nearly every pose is a state of its own
    said = r"error: --spacing 1e-06 would make up to \d+ states \(the cells of that size"
    assert re.match(said, err)
    assert "more than the 1448 this machine can simulate" in err
    assert re.search(r"give a spacing of at least \S+ m\n$", err)
    assert err.count("\n") == 1 and not out.exists()
