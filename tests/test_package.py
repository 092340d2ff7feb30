"""The package as a user installs it: version, licence, type hints, and the presets of a ``configs/`` folder."""

import sys
import tomllib
from pathlib import Path

import pytest

import jaxhybrid
from jaxhybrid import cli

REPO = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())

#: every preset of the repository's configs/experiment and the command it is made for
PRESETS = {"paper_handshake": "run", "paper_striking": "run", "sawyer_loo": "evaluate", "rho_sweep": "sweep"}


def test_version_is_the_pyproject_version():
    from importlib.metadata import version

    assert jaxhybrid.__version__ == PYPROJECT["project"]["version"] == version("jaxhybrid")


def test_the_command_line_tells_its_version(capsys):
    with pytest.raises(SystemExit) as exit_:
        cli.main(["--version"])
    assert exit_.value.code == 0 and capsys.readouterr().out == f"jaxhybrid {jaxhybrid.__version__}\n"


def test_version_without_installed_metadata_reads_pyproject(monkeypatch):
    import importlib.metadata

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "version", missing)
    assert jaxhybrid._version() == PYPROJECT["project"]["version"]


def test_licence_and_type_hints_ship():
    assert PYPROJECT["project"]["license"] == "BSD-3-Clause" and "LICENSE" in PYPROJECT["project"]["license-files"]
    text = (REPO / "LICENSE").read_text()
    assert text.startswith("BSD 3-Clause License") and "the jaxhybrid authors" in text
    assert (REPO / "jaxhybrid" / "py.typed").is_file()
    assert "py.typed" in PYPROJECT["tool"]["setuptools"]["package-data"]["jaxhybrid"]
    assert "## Unreleased" in (REPO / "CHANGELOG.md").read_text()


@pytest.fixture
def user_configs(tmp_path):
    """A folder holding ``configs/experiment/x.yaml`` (a user's preset) and ``configs/task/mine.yaml``."""
    (tmp_path / "configs" / "experiment").mkdir(parents=True)
    (tmp_path / "configs" / "experiment" / "x.yaml").write_text(
        "# @package _global_\ndefaults:\n  - override /task: striking\noptimizer:\n  num_updates: 7\n")
    (tmp_path / "configs" / "task").mkdir()
    (tmp_path / "configs" / "task" / "mine.yaml").write_text("name: mine\ngoals: [[0.3, -0.2, 0.1]]\n")
    return tmp_path


def test_a_configs_folder_in_the_working_directory_is_searched(user_configs, monkeypatch):
    monkeypatch.chdir(user_configs)
    assert cli.config_search_overrides([]) == [f"hydra.searchpath=['file://{user_configs.resolve() / 'configs'}']"]
    cfg = cli.compose_config("run", ["+experiment=x"])
    assert cfg["task"]["name"] == "striking" and cfg["optimizer"]["num_updates"] == 7
    assert cfg["optimizer"]["num_runs"] == 5  # the packaged defaults under the preset
    assert cli.compose_config("run", ["task=mine"])["task"]["goals"] == [[0.3, -0.2, 0.1]]  # a group of its own
    # a --config-dir or a search path of the user's own wins over ./configs
    assert cli.config_search_overrides(["--config-dir", "/elsewhere"]) == []
    assert cli.config_search_overrides(["hydra.searchpath=[pkg://mine]"]) == []


def test_the_command_line_applies_a_local_preset(user_configs, monkeypatch, capsys):
    monkeypatch.chdir(user_configs)
    monkeypatch.setattr(sys, "argv", list(sys.argv))  # main() sets sys.argv for hydra
    cli.main(["run", "+experiment=x", "--cfg", "job"])  # prints the composed job config, runs nothing
    out = capsys.readouterr().out
    assert "name: striking" in out and "num_updates: 7" in out


def test_config_dir_finds_the_presets_from_anywhere(user_configs, tmp_path_factory):
    elsewhere = tmp_path_factory.mktemp("elsewhere")
    cfg = cli.compose_config("run", ["--config-dir", str(user_configs / "configs"), "+experiment=x"], cwd=elsewhere)
    assert cfg["task"]["name"] == "striking"


def test_without_a_configs_folder_the_packaged_defaults_work(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert cli.config_search_overrides([]) == []
    cfg = cli.compose_config("run", [])
    assert cfg["task"]["name"] == "handshake" and cfg["robot"]["name"] == "coman"
    with pytest.raises(SystemExit) as exit_:
        cli.main(["run", "+experiment=paper_striking"])
    err = capsys.readouterr().err
    assert exit_.value.code == 2
    assert "experiment: no preset 'paper_striking'" in err and "--config-dir" in err


def test_a_misspelt_preset_names_the_ones_there(user_configs, monkeypatch, capsys):
    monkeypatch.chdir(user_configs)
    with pytest.raises(SystemExit):
        cli.main(["run", "+experiment=y"])
    assert "presets found: x" in capsys.readouterr().err


def test_overrides_stay_one_run_of_positional_arguments():
    extra = ["hydra.searchpath=['file:///c']"]
    assert cli.with_overrides(["a=1", "--cfg", "job"], extra) == [*extra, "a=1", "--cfg", "job"]
    assert cli.with_overrides(["--cfg", "job", "a=1"], extra) == ["--cfg", "job", *extra, "a=1"]
    assert cli.with_overrides(["-m"], extra) == ["-m", *extra]


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_the_repositorys_presets_compose(name, monkeypatch):
    monkeypatch.chdir(REPO)
    cfg = cli.compose_config(PRESETS[name], [f"+experiment={name}"])
    if name.startswith("paper_"):
        assert cfg["task"]["name"] == name.removeprefix("paper_") and cfg["robot"]["name"] == "coman"
        assert cfg["optimizer"]["num_runs"] == 5 and len(cfg["task"]["goals"]) == 2
    elif name == "sawyer_loo":
        assert cfg["demos"]["name"] == "sawyer_pouring" and cfg["evaluate"]["num_seeds"] == 5
    else:
        assert cfg["sweep"]["d_floor"] == [1e-4, 1e-3, 1e-2, 1e-1] and len(cfg["sweep"]["seeds"]) == 5


def test_every_repository_preset_is_listed():
    assert {p.stem for p in (REPO / "configs" / "experiment").glob("*.yaml")} == set(PRESETS)
