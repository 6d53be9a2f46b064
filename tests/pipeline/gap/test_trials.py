"""Trial traces from bags (through ingest, the exploration's map and segmentation) and from the
public implementation's logs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from metanav.cli import main
from metanav.core.events import Events
from metanav.core.provenance import Provenance, read_provenance
from metanav.pipeline.errors import TrialsError
from metanav.pipeline.gap.trials import (
    decision_columns,
    is_public_log,
    read_public_log,
    trials_from_bags,
    trials_from_logs,
)

# A hand-written log of the public implementation: iteration, state, reward, inference time (s),
# winner, the MC's probability of the winner, normalised entropies of MF and MB, filtered MC time.
PUBLIC_LOG = """\
0 0 0 0.0 MB 0.5 0.0 0.0 0.0
1 0 0 0.0 MF 0.5 1.0 1.0 6.3e-05
2 1 0 0.0013 MB 0.75 0.9 0.5 6.7e-05
3 2 0 6e-07 MF 0.9 0.4 0.8 6.4e-05
4 18 1 2e-06 MF 0.8 0.3 0.7 6.3e-05
5 32 0 0.002 MB 0.6 0.5 0.2 6.3e-05
"""


def test_public_log_rows_become_steps_with_the_reward_of_the_next_line(tmp_path: Path) -> None:
    log = tmp_path / "exp0_MFvsMB_entropy_and_cost_coeff7_log.dat"
    log.write_text(PUBLIC_LOG)
    assert is_public_log(log)
    frame = read_public_log(log, run=3, agent="MC-EC", seed=9).to_pandas()
    assert len(frame) == 5  # the last line's outcome was never logged
    assert frame["step"].tolist() == [0, 1, 2, 3, 4]
    assert frame["state"].tolist() == [0, 0, 1, 2, 18]
    assert frame["next_state"].tolist() == [0, 1, 2, 18, 32]
    # line N's reward belongs to action N - 1: the arrival in 18 (line 4) pays action 3
    assert frame["reward"].tolist() == [0.0, 0.0, 0.0, 1.0, 0.0]
    assert frame["winner"].tolist() == ["MB", "MF", "MB", "MF", "MF"]
    assert frame["p_mb"].tolist() == pytest.approx([0.5, 0.5, 0.75, 0.1, 0.2])
    assert frame["h_mf"].tolist() == pytest.approx([0.0, 3.0, 2.7, 1.2, 0.9])  # bits
    assert frame["h_mb"].tolist() == pytest.approx([0.0, 3.0, 1.5, 2.4, 2.1])
    assert frame["cost_ns"].tolist() == [0, 0, 1_300_000, 600, 2000]
    assert frame["action"].isna().all()
    assert set(frame["run"]) == {3}
    assert set(frame["seed"]) == {9}


def test_logs_command_writes_trials_and_lists_what_was_not_recorded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    logs = []
    for i in range(2):
        logs.append(tmp_path / f"run{i}.dat")
        logs[-1].write_text(PUBLIC_LOG)
    assert main(["trials", *map(str, logs), "-o", str(tmp_path / "out")]) == 0
    err = capsys.readouterr().err
    assert "2 runs, 10 steps" in err
    assert "not recorded (null): action, cost_ops, mc_ns, learn_ns" in err
    path = tmp_path / "out" / "trials.parquet"
    provenance = read_provenance(path, "traces", 1)
    assert provenance.summary["not_recorded"] == ["action", "cost_ops", "mc_ns", "learn_ns"]
    assert pq.read_table(path).column("run").to_pylist() == [0] * 5 + [1] * 5


def test_bad_logs_are_one_line_errors(tmp_path: Path) -> None:
    log = tmp_path / "bad.dat"
    log.write_text(PUBLIC_LOG.replace("3 2 0 6e-07", "3 two 0 6e-07"))
    with pytest.raises(TrialsError, match=r"line 4: '3 two 0 6e-07 MF.*is not a log row"):
        read_public_log(log)
    short = tmp_path / "short.dat"
    short.write_text("0 0 0 0.0 MB 0.5\n1 0 0 0.0 MB 0.5\n")
    with pytest.raises(TrialsError, match="rows of 6 fields, not the 9"):
        read_public_log(short)
    assert not is_public_log(short)
    with pytest.raises(TrialsError, match="no log given"):
        trials_from_logs([], tmp_path)


def test_decisions_are_tied_to_their_own_command() -> None:
    commands = np.array([100, 200, 300, 400])
    t = np.array([90, 100, 150, 195, 210, 260, 310, 390, 450])
    kind = np.array(
        ["expert", "inference_ns", "reward", "expert", "reward", "reward", "reward", "expert",
         "reward"]
    )  # fmt: skip
    value = np.array([1, 5000, 0.0, 0, 0.5, 0.25, 1.0, 1, 0.0])
    events = Events(t=t, kind=kind, value=value, bag=np.full(len(t), "b"))
    out = decision_columns(np.array([100, 200, 400]), commands, events, "b")
    assert out["expert"].tolist() == [1.0, 0.0, 1.0]
    assert np.isnan(out["inference_ns"][1:]).all() and out["inference_ns"][0] == 5000
    # action 200's outcome: 0.5 + 0.25 in (200, 300]; action 400's: the 0.0 at 450
    assert out["reward"].tolist() == [0.0, 0.75, 0.0]


# ------------------------------------------------------------------------------- from bags

STORE = get_typestore(Stores.ROS1_NOETIC)
POSE = "geometry_msgs/msg/PoseStamped"
T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def _pose(t: int, x: float) -> bytes:
    m = STORE.types
    stamp = m["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
    header = m["std_msgs/msg/Header"](seq=0, stamp=stamp, frame_id="map")
    pose = m["geometry_msgs/msg/Pose"](
        position=m["geometry_msgs/msg/Point"](x=x, y=0.0, z=0.0),
        orientation=m["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
    )
    return STORE.serialize_ros1(m[POSE](header=header, pose=pose), POSE)


def _std(kind: str, value: object) -> bytes:
    return STORE.serialize_ros1(STORE.types[kind](data=value), kind)


def _trial_bag(path: Path, *, rewarded: bool = True, start: int = T0) -> Path:
    """The robot walks +x through states 0 (x=0), 1 (x=1), 2 (x=2), one action per state."""
    with Writer(path) as writer:
        conns = {
            "/pose": writer.add_connection("/pose", POSE, typestore=STORE),
            "/decision/action": writer.add_connection(
                "/decision/action", "std_msgs/msg/Int32", typestore=STORE
            ),
            "/decision/expert": writer.add_connection(
                "/decision/expert", "std_msgs/msg/String", typestore=STORE
            ),
            "/decision/inference_ns": writer.add_connection(
                "/decision/inference_ns", "std_msgs/msg/Int64", typestore=STORE
            ),
        }
        if rewarded:
            conns["/decision/reward"] = writer.add_connection(
                "/decision/reward", "std_msgs/msg/Float64", typestore=STORE
            )
        for i in range(41):  # x from 0 to 2 m in 5 cm steps, 100 ms apart
            t = start + i * 100 * MS
            writer.write(conns["/pose"], t, _pose(t, 0.05 * i))
        for k, (expert, cost) in enumerate([("MB", 2_000_000), ("MF", 1_000)]):
            t = start + (1 + k * 10) * 100 * MS  # commands at x = 0.05 and x = 0.55
            writer.write(conns["/decision/expert"], t - MS, _std("std_msgs/msg/String", expert))
            writer.write(conns["/decision/inference_ns"], t - MS, _std("std_msgs/msg/Int64", cost))
            writer.write(conns["/decision/action"], t, _std("std_msgs/msg/Int32", 0))
            if rewarded:
                writer.write(
                    conns["/decision/reward"],
                    start + (11 + k * 10) * 100 * MS + MS,
                    _std("std_msgs/msg/Float64", float(k)),
                )
    return path


@pytest.fixture
def state_map(tmp_path: Path) -> Path:
    import pyarrow as pa

    from metanav.core.atomic import write_parquet_atomic
    from metanav.core.schemas import STATES

    table = pa.table(
        {"state": [0, 1, 2], "x": [0.0, 1.0, 2.0], "y": [0.0, 0.0, 0.0], "samples": [1, 1, 1]},
        schema=STATES.arrow,
    )
    path = tmp_path / "map" / "states.parquet"
    provenance = Provenance("states", 1, summary={"n_states": 3, "frame": "map"})
    write_parquet_atomic(table, path, provenance)
    return path


def test_trial_bags_are_mapped_segmented_and_joined_with_the_decisions(
    tmp_path: Path, state_map: Path
) -> None:
    bags = [_trial_bag(tmp_path / "a.bag"), _trial_bag(tmp_path / "b.bag")]
    result = trials_from_bags(bags, state_map, tmp_path / "out")
    assert (result.runs, result.steps) == (2, 4)
    frame = pq.read_table(result.path).to_pandas()
    one = frame[frame["run"] == 0]
    # commands at x = 0.05 (state 0) and x = 0.55 (state 1): each ends at the next state change
    assert one["state"].tolist() == [0, 1]
    assert one["next_state"].tolist() == [1, 2]
    assert one["action"].tolist() == [0, 0]
    assert one["winner"].tolist() == ["MB", "MF"]
    assert one["cost_ns"].tolist() == [2_000_000, 1_000]
    assert one["reward"].tolist() == [0.0, 1.0]
    assert set(result.not_recorded) == {"p_mb", "h_mf", "h_mb", "cost_ops", "mc_ns", "learn_ns"}
    provenance = read_provenance(result.path, "traces", 1)
    assert provenance.parameters["map"]["n_states"] == 3
    assert provenance.parameters["map"]["path"] == str(state_map)


def test_trial_bags_without_reward_need_the_rewarded_state(
    tmp_path: Path, state_map: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bags = [_trial_bag(tmp_path / "a.bag", rewarded=False)]
    with pytest.raises(
        TrialsError, match=r"record no reward.*; give the rewarded state with reward_s"
    ):
        trials_from_bags(bags, state_map, tmp_path / "out")
    assert main(["trials", str(bags[0]), "--map", str(state_map), "-o", str(tmp_path / "o")]) == 1
    assert capsys.readouterr().err.endswith("; give the rewarded state with --reward-state S\n")
    assert main(["trials", str(bags[0]), "--map", str(state_map), "--reward-state", "2",
                 "-o", str(tmp_path / "out")]) == 0  # fmt: skip
    frame = pq.read_table(tmp_path / "out" / "trials.parquet").to_pandas()
    assert frame["reward"].tolist() == [0.0, 1.0]
    assert main(["trials", str(bags[0]), "-o", str(tmp_path / "x")]) == 1  # no --map


def test_trials_takes_the_ingest_flags_its_errors_advise(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a damaged trial bag says "--salvage": the command must have it
    bag = tmp_path / "t.bag"
    bag.write_bytes(b"#ROSBAG V2.0\n" + bytes(64))
    code = main(["trials", str(bag), "--map", str(tmp_path / "s.parquet"), "-o", str(tmp_path)])
    assert code == 1
    assert main(["trials", "--help"]) == 0
    helptext = capsys.readouterr().out
    assert "--salvage" in helptext and "--typestore" in helptext


@pytest.mark.parametrize(
    ("row", "says"),
    [
        ("1 26.5 0 0.001 MB 0.5 1 1 0.1", "a state must be an integer from 0"),  # not read as 26
        ("1 1e20 0 0.001 MB 0.5 1 1 0.1", "a state must be an integer from 0"),
        ("1 -3 0 0.001 MB 0.5 1 1 0.1", "a state must be an integer from 0"),
        ("1 3 1e400 0.001 MB 0.5 1 1 0.1", "a reward must be a number within"),
        ("1 3 1e308 0.001 MB 0.5 1 1 0.1", "a reward must be a number within"),
        ("1 3 0 1e15 MB 0.5 1 1 0.1", "a time must be seconds from 0 to a day"),
        ("1 3 0 0.001 MB -5 1 1 0.1", "the expert's probability must lie in 0..1"),
        ("1 nan 0 0.001 MB 0.5 1 1 0.1", "is not a log row"),
        ("1 3 0", "is not a log row"),  # a short row: its missing fields were a TypeError
    ],
)
def test_a_log_row_that_is_not_a_step_is_named(tmp_path: Path, row: str, says: str) -> None:
    log = tmp_path / "bad.dat"
    log.write_text(f"0 1 0 0.001 MF 0.5 1 1 0.1\n{row}\n2 2 0 0.001 MB 0.5 1 1 0.1\n")
    with pytest.raises(TrialsError, match=rf"^'{log}' line 2: '{row}.*{says}"):
        read_public_log(log)
