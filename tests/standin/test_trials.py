"""``metanav synth trials``: closed-loop trials on the stand-in, with the decision topics."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest
from rosbags.highlevel import AnyReader

from metanav.cli import main
from metanav.core.atomic import write_parquet_atomic
from metanav.core.provenance import Provenance
from metanav.core.schemas import STATES
from metanav.sim.errors import SimError
from metanav.sim.task import load_task
from metanav.standin.arena import default_arena, even_centres
from metanav.standin.errors import StandinError
from metanav.standin.recorder import OdometryModel, odometry
from metanav.standin.robot import RobotParams
from metanav.standin.trials import TrialsConfig, default_task, run_trial, synth_trials


@pytest.fixture
def stand_in_map(tmp_path: Path) -> Path:
    centres = even_centres(default_arena(), 0.75, RobotParams().radius)
    table = pa.table(
        {
            "state": np.arange(len(centres), dtype=np.int32),
            "x": centres[:, 0],
            "y": centres[:, 1],
            "samples": np.ones(len(centres), dtype=np.int64),
        },
        schema=STATES.arrow,
    )
    path = tmp_path / "explore" / "states.parquet"
    provenance = Provenance("states", 1, summary={"n_states": len(centres), "frame": "map"})
    write_parquet_atomic(table, path, provenance)
    return path


def _topics(bag: Path) -> dict[str, list[object]]:
    found: dict[str, list[object]] = {}
    with AnyReader([bag]) as reader:
        for conn, _, raw in reader.messages():
            found.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return found


def test_synth_trials_records_bags_with_the_decision_topics(
    tmp_path: Path, stand_in_map: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "trials"
    args = ["synth", "trials", "--map", str(stand_in_map), "-o", str(out), "--agent", "MC-EC",
            "--trials", "2", "--steps", "30", "--seed", "3", "--cost", "ops",
            "--block", "14,18"]  # fmt: skip
    assert main(args) == 0
    err = capsys.readouterr().err
    assert "trial_000.bag: 30 actions" in err
    assert "blocked: a wall at x 4.29-4.34" in err
    record = json.loads((out / "trials.json").read_text())
    assert record["wall"] == pytest.approx([4.295, 0.9, 4.345, 1.71], abs=0.011)
    task = load_task(out / "task.toml")
    assert task.initial_states == (0, 36)
    assert task.reward_state == 24
    topics = _topics(out / "trial_000.bag")
    assert len(topics["/decision/action"]) == 30
    experts = [m.data for m in topics["/decision/expert"]]  # type: ignore[attr-defined]
    assert len(experts) == 30
    assert set(experts) <= {"MF", "MB"}
    # the ops cost model measures no time: no inference topic; the backups are counted
    assert "/decision/inference_ns" not in topics
    assert len(topics["/decision/inference_ops"]) == 30
    assert {"/odom", "/tf", "/mobile_base/events/bumper", "/decision/state"} <= set(topics)
    # same seed: the same bag, byte for byte
    again = tmp_path / "again"
    assert main([*args[:5], str(again), *args[6:]]) == 0
    assert (again / "trial_001.bag").read_bytes() == (out / "trial_001.bag").read_bytes()


def test_a_trial_pays_on_arrival_and_carries_the_robot_back() -> None:
    arena = default_arena()
    centres = even_centres(arena, 0.75, RobotParams().radius)
    # a goal next to the start, so that a short trial reaches it
    task = default_task(arena, centres, 120)
    task = type(task)(120, (0,), 5, 1.0, ())
    run = run_trial(
        TrialsConfig(agent="MB", steps=120, seed=1, cost="ops"), task, arena, centres, 0
    )
    cols = run.columns
    paid = np.flatnonzero(cols["reward"] > 0)
    assert paid.size >= 1
    assert (cols["next_state"][paid] == 5).all()
    after = paid[paid + 1 < len(cols["state"])] + 1
    assert (cols["next_state"][after] == 0).all()  # carried back to the initial state
    assert all(run.outcomes[k].next_state == 0 for k in after)
    # each carry is the experimenter's hand: a carried tick, no wheel motion in the odometry
    timeline = run.robot.timeline()
    assert len(timeline.carried) == len(after) > 0
    odo = odometry(timeline, OdometryModel(), np.random.default_rng(0))
    k = timeline.carried
    assert (odo.x[k] == odo.x[k - 1]).all() and (odo.v[k] == 0.0).all()


def test_synth_trials_refuses_table_changes_and_unknown_states(
    tmp_path: Path, stand_in_map: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    task = tmp_path / "task.toml"
    task.write_text(
        "steps = 10\ninitial_states = [0]\n[reward]\nstate = 5\nvalue = 1.0\n"
        "[[change]]\nat = 5\nblock = [14, 18]\n"
    )
    base = ["synth", "trials", "--map", str(stand_in_map), "-o", str(tmp_path / "o")]
    assert main([*base, "--task", str(task), "--trials", "1"]) == 1
    assert capsys.readouterr().err.endswith("block a passage with --block (S1, S2)\n")
    assert main([*base, "--block", "14,99", "--trials", "1", "--steps", "5"]) == 1
    assert capsys.readouterr().err == (
        "error: --block (14, 99) names state 99; the map has states 0..37\n"
    )
    assert main([*base, "--trials", "0"]) == 1
    assert capsys.readouterr().err == "error: --trials 0 must be at least 1\n"
    from metanav.standin.trials import synth_trials

    with pytest.raises(StandinError, match=r"'block' change of the table; on the robot, .* block="):
        synth_trials(tmp_path / "o", np.zeros((38, 2)), TrialsConfig(), load_task(task))
    with pytest.raises(StandinError, match=r"^trials=0 must be at least 1$"):
        TrialsConfig(trials=0)
    with pytest.raises(StandinError, match=r"^move_goal=38 names no state of the map \(0\.\.37\)$"):
        synth_trials(tmp_path / "o", np.zeros((38, 2)), TrialsConfig(move_goal=38))
    with pytest.raises(StandinError, match=r"^block='x' must be two states S1,S2$"):
        from metanav.standin.trials import parse_pair

        parse_pair("x")


def test_unknown_agents_and_presets_are_refused_before_any_trial(tmp_path: Path) -> None:
    centres = even_centres(default_arena(), 0.75, RobotParams().radius)
    out = tmp_path / "o"
    with pytest.raises(
        SimError, match=r"^agent='XX' is not an agent; choose from MF, MB, MC-EC, MC-E,"
    ):
        synth_trials(out, centres, TrialsConfig(agent="XX", trials=1, steps=5))
    with pytest.raises(SimError, match=r"^preset='papr' must be one of paper, public-code$"):
        synth_trials(out, centres, TrialsConfig(preset="papr", trials=1, steps=5))
    assert not out.exists()


def test_synth_trials_read_back_through_metanav_trials(tmp_path: Path, stand_in_map: Path) -> None:
    """The recorder's conventions (expert before its command, reward at the action's end) are
    the ones `metanav trials` reads: winners and rewards come back step for step."""
    out, task = tmp_path / "bags", str(_near_goal(tmp_path))
    assert main(["synth", "trials", "--map", str(stand_in_map), "-o", str(out), "--agent", "MB",
                 "--trials", "1", "--steps", "60", "--seed", "4", "--task", task]) == 0  # fmt: skip
    record = json.loads((out / "trials.json").read_text())
    # trials.json carries the provenance the Parquet files do: the map and task with their sha256
    provenance = record["provenance"]
    assert provenance["schema"] == "trials-record" and provenance["parameters"]["seed"] == 4
    assert [Path(i["path"]).name for i in provenance["inputs"]] == [stand_in_map.name, "near.toml"]
    assert all(len(i["sha256"]) == 64 for i in provenance["inputs"])
    assert main(["trials", str(out / "trial_000.bag"), "--map", str(stand_in_map), "--agent", "MB",
                 "-o", str(tmp_path / "traces")]) == 0  # fmt: skip
    import pyarrow.parquet as pq

    frame = pq.read_table(tmp_path / "traces" / "trials.parquet").to_pandas()
    topics = _topics(out / "trial_000.bag")
    assert len(frame) == 60
    assert frame["winner"].tolist() == [m.data for m in topics["/decision/expert"]]  # type: ignore[attr-defined]
    assert frame["cost_ns"].tolist() == [m.data for m in topics["/decision/inference_ns"]]  # type: ignore[attr-defined]
    assert frame["cost_ops"].tolist() == [m.data for m in topics["/decision/inference_ops"]]  # type: ignore[attr-defined]
    assert frame["reward"].sum() == record["trials"][0]["reward"] > 0
    states = [m.data for m in topics["/decision/state"]]  # type: ignore[attr-defined]
    assert frame["next_state"].tolist() == states


def _near_goal(tmp_path: Path) -> Path:
    task = tmp_path / "near.toml"
    task.write_text("steps = 60\ninitial_states = [0]\n[reward]\nstate = 5\nvalue = 1.0\n")
    return task


def test_a_trial_bag_is_replaced_only_once_the_new_one_is_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from dataclasses import replace

    from metanav.core.errors import OutputError
    from metanav.standin.trials import synth_trials

    centres = even_centres(default_arena(), 0.75, RobotParams().radius)
    config = TrialsConfig(agent="MF", trials=1, steps=5, cost="ops", fmt="ros2-sqlite3")
    out = tmp_path / "trials"
    synth_trials(out, centres, config)
    bag = out / "trial_000"
    before = {p.name: p.read_bytes() for p in bag.iterdir()}

    def broken(msgs: object, path: Path, *args: object, **kwargs: object) -> None:
        path.mkdir()
        (path / "metadata.yaml").write_text("half")
        raise OutputError("disk full")

    monkeypatch.setattr("metanav.standin.trials.write_bag", broken)
    with pytest.raises(OutputError, match="disk full"):
        synth_trials(out, centres, config)
    assert {p.name: p.read_bytes() for p in bag.iterdir()} == before  # the old bag, whole
    assert not [p for p in out.iterdir() if p.name.startswith(".")]
    monkeypatch.undo()
    synth_trials(out, centres, replace(config, seed=4))
    assert {p.name: p.read_bytes() for p in bag.iterdir()} != before
    assert not [p for p in out.iterdir() if p.name.startswith(".")]


def test_trials_whose_bags_cannot_fit_are_refused_before_the_first(tmp_path: Path) -> None:
    from metanav.standin.errors import StandinOptionError
    from metanav.standin.options import check_bag_disk

    with pytest.raises(StandinOptionError, match=r"^trials=10{20} of 300 actions make about "):
        check_bag_disk(tmp_path / "t", 10**20, 300, "none")
    check_bag_disk(tmp_path / "t", 2, 300, "lz4")  # a couple of short trials: fine
