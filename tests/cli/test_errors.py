"""OptionError, and the command line's spelling of the arguments that messages name."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from metanav.cli import main
from metanav.cli._flags import flags_of, in_flags
from metanav.core.errors import OptionError
from metanav.pipeline.errors import StepsError, StepsOptionError
from metanav.pipeline.transitions.steps import SegmentOptions


def test_an_option_error_is_its_stage_error_and_survives_a_worker() -> None:
    with pytest.raises(StepsError) as caught:
        SegmentOptions(smooth=-1.0)
    err = caught.value
    assert isinstance(err, OptionError) and err.argument == "smooth"
    # raised in a worker process, it comes back to the parent whole
    back = pickle.loads(pickle.dumps(err))
    assert type(back) is StepsOptionError
    assert (back.argument, str(back)) == ("smooth", "smooth=-1.0 must be a number >= 0")


def test_names_become_the_flags_of_the_command_that_ran() -> None:
    transitions = ["transitions", "a.bag", "-o", "out"]
    assert in_flags("infer_by='x' must be one of auto", transitions) == (
        "--infer-by 'x' must be one of auto"
    )
    # a flag of another name, a switch, and a name the library spells like the flag's parameter
    assert in_flags("band=-1.0; pass salvage=True; infer=True", transitions) == (
        "--boundary-band -1.0; pass --salvage; --infer-actions"
    )
    assert in_flags("method='kmeans' needs states=K", transitions) == (
        "--method 'kmeans' needs --states K"
    )
    # only whole names: not the end of a longer name, nor inside a path
    assert in_flags("n_states=3 in '/runs/seed=1'", transitions) == "n_states=3 in '/runs/seed=1'"
    # a switch's "off" flag; names the command has no flag for keep their Python spelling
    assert in_flags("summary=False", ["figures", "out"]) == "--no-summary"
    assert in_flags("dwell=-1.0", transitions) == "--dwell -1.0"
    assert in_flags("rest_speed=-1.0", transitions) == "rest_speed=-1.0"  # no flag: as named
    # the per-command table: synth_explore's output is synth explore's --out
    assert in_flags("output='x.db'; pass force=True", ["--debug", "synth", "explore"]) == (
        "--out 'x.db'; pass --force"
    )
    assert "output" not in flags_of(["synth", "trials"])


def test_an_interrupt_inside_compiled_code_is_an_interrupt_not_a_bug(
    capsys: pytest.CaptureFixture[str],
) -> None:
    """Ctrl-C while numba's kernel runs surfaces as a SystemError around the KeyboardInterrupt
    ("returned a result with an exception set"): said as `error: interrupted`, exit 130."""
    from metanav.cli import _interrupted, _interruption_behind
    from metanav.cli._conduct import Terminated

    def native_call(stop: BaseException) -> SystemError:
        try:
            try:
                raise stop
            except BaseException as err:
                raise SystemError("run_kernel returned a result with an exception set") from err
        except SystemError as wrapped:
            return wrapped

    behind = _interruption_behind(native_call(KeyboardInterrupt()))
    assert isinstance(behind, KeyboardInterrupt)
    assert _interrupted(behind, debug=False) == 130
    assert capsys.readouterr().err == "error: interrupted\n"
    assert _interrupted(_interruption_behind(native_call(Terminated())), debug=False) == 143  # type: ignore[arg-type]
    assert capsys.readouterr().err == "error: terminated\n"
    assert _interruption_behind(native_call(ValueError("x"))) is None
    assert _interruption_behind(RuntimeError("y")) is None


def test_a_refused_value_is_a_value_error_too() -> None:
    """Issue 22, item 6: `except ValueError` catches metanav's refusals, naming the argument."""
    with pytest.raises(ValueError, match=r"infer_by='x' must be one of") as caught:
        SegmentOptions(infer_by="x")
    assert isinstance(caught.value, OptionError) and caught.value.argument == "infer_by"
    assert pickle.loads(pickle.dumps(caught.value)).argument == "infer_by"


@pytest.mark.parametrize("flag", ["-o", "--out"])
def test_an_empty_output_path_is_refused_not_the_current_folder(
    flag: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["transitions", "x.bag", flag, ""]) == 1
    assert (
        capsys.readouterr().err
        == f"error: {flag} '' names no path; give the folder to write into\n"
    )
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("code", "says"),
    [
        (28, "error: the disk is full: free some space or write elsewhere ('/x/t.parquet')\n"),
        (27, "error: a file grew past the file-size limit (ulimit -f): raise it or write less "
             "('/x/t.parquet')\n"),
        (13, "error: permission denied: write elsewhere, or change the folder's permissions "
             "('/x/t.parquet')\n"),
    ],
)  # fmt: skip
def test_what_the_machine_refuses_is_one_line_not_a_bug(
    code: int,
    says: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import metanav.sim.figures

    monkeypatch.chdir(tmp_path)  # `figures` takes its folder's lock, beside it

    def refused(*args: object, **kwargs: object) -> None:
        raise OSError(code, "refused", "/x/t.parquet")

    monkeypatch.setattr(metanav.sim.figures, "figures_from_traces", refused)
    assert main(["figures", "somewhere"]) == 1
    assert capsys.readouterr().err == says
