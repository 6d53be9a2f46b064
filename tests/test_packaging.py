"""One installed name: the wheel holds the package ``metanav`` alone, and a user's own ``sim.py``,
``agents.py``, ``pipeline.py`` or ``standin.py`` beside their work does not shadow any of it
(docs/architecture.md, "One installed name")."""

from __future__ import annotations

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TABLE = ROOT / "data" / "real-arena" / "realistic"
TASK = ROOT / "data" / "tasks" / "paper_real_arena.toml"
FOLDERS = ("sim", "agents", "pipeline", "standin")


def test_the_wheel_installs_one_top_level_package(tmp_path: Path) -> None:
    tree = tmp_path / "src"
    tree.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, tree / name)
    for name in ("metanav", *FOLDERS):  # metanav's links into the folders are copied as links
        shutil.copytree(ROOT / name, tree / name, symlinks=True,
                        ignore=shutil.ignore_patterns("__pycache__", "*.nbi", "*.nbc"))  # fmt: skip
    built = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--no-build-isolation",
         "-w", str(tmp_path / "wheel"), str(tree)],
        capture_output=True, text=True, check=False, timeout=240,
    )  # fmt: skip
    assert built.returncode == 0, built.stderr
    (wheel,) = (tmp_path / "wheel").glob("metanav-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    assert {n.split("/")[0] for n in names} == {
        "metanav",
        wheel.name.split("-py")[0] + ".dist-info",
    }
    for module in ("sim/kernel.py", "agents/mb.py", "pipeline/ingest/read.py", "standin/trials.py",
                   "core/table.py", "cli/__init__.py"):  # fmt: skip
        assert f"metanav/{module}" in names


@pytest.mark.parametrize("folder", FOLDERS)
def test_the_installed_packages_are_the_folders_at_the_top(folder: str) -> None:
    # the brief's folders hold the code; metanav/<folder> is a link to it, which git keeps
    link = ROOT / "metanav" / folder
    assert link.is_symlink()
    assert link.resolve() == (ROOT / folder).resolve()


def test_a_users_files_named_like_the_folders_do_not_shadow_metanav(tmp_path: Path) -> None:
    for name in FOLDERS:
        (tmp_path / f"{name}.py").write_text(f"raise SystemExit('the user\\'s {name}.py ran')\n")
    script = (
        "import gymnasium as gym\n"
        "import metanav.sim.env\n"
        "from metanav.sim.replicate import replicate\n"
        "from metanav.pipeline.ingest.read import ingest\n"
        "import metanav.standin.trials\n"
        f"env = gym.make('metanav/Table-v0', table={str(TABLE)!r}, task={str(TASK)!r})\n"
        "state, info = env.reset(seed=0)\n"
        "print(int(state), env.observation_space.n)\n"
        f"done = replicate({str(TABLE)!r}, {str(TASK)!r}, 'rep', agents='MF', runs=1, cost='ops',"
        " workers=1, progress=False)\n"
        "import sim\n"  # the user's own module is theirs to import
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, check=False, timeout=120)  # fmt: skip
    assert done.returncode == 1
    assert done.stderr.strip().splitlines()[-1] == "the user's sim.py ran"
    state, n_states = (int(v) for v in done.stdout.split())
    assert n_states == 38
    assert 0 <= state < n_states

    assert (tmp_path / "rep" / "traces.parquet" / "agent=MF").is_dir()
    metanav = Path(sys.executable).with_name("metanav")
    cli = subprocess.run([metanav, "--version"], cwd=tmp_path,
                         capture_output=True, text=True, check=False, timeout=60)  # fmt: skip
    assert cli.returncode == 0, cli.stderr


def test_every_exported_name_loads_under_metanav_beside_a_users_files(tmp_path: Path) -> None:
    # the packages' lazy exports import their modules by the package's own name, never by the
    # bare folder's (which a user's agents.py, or openai-agents', would answer)
    for name in FOLDERS:
        (tmp_path / f"{name}.py").write_text(f"raise SystemExit('the user\\'s {name}.py ran')\n")
    script = (
        "import importlib, inspect\n"
        "packages = ['metanav.agents', 'metanav.sim', 'metanav.pipeline.ingest',\n"
        "            'metanav.pipeline.transitions', 'metanav.pipeline.gap', 'metanav.standin',\n"
        "            'metanav.core']\n"
        "count = 0\n"
        "for package in packages:\n"
        "    module = importlib.import_module(package)\n"
        "    for name in module.__all__:\n"
        "        value = getattr(module, name)\n"
        "        plain = inspect.isclass(value) or inspect.isfunction(value)\n"
        "        home = value.__module__ if plain else package\n"
        "        assert home.startswith('metanav.'), (package, name, home)\n"
        "        count += 1\n"
        "import sys\n"
        "top = ('sim', 'agents', 'pipeline', 'standin')\n"
        "bare = sorted(m for m in sys.modules if m.split('.')[0] in top)\n"
        "print(count, bare)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], cwd=tmp_path, capture_output=True,
                          text=True, check=False, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    count, bare = done.stdout.split(" ", 1)
    assert int(count) >= 70
    assert bare.strip() == "[]"


def test_gymnasiums_module_form_makes_the_environment_in_one_call() -> None:
    script = (
        "import gymnasium as gym\n"
        f"env = gym.make('metanav.sim.env:metanav/Table-v0', table={str(TABLE)!r}, "
        f"task={str(TASK)!r})\n"
        "print(env.observation_space.n, env.action_space.n)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          check=False, timeout=120)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["38", "8"]
