"""The README's Python quick start runs as pasted, and its set-up commands match .ci/run."""

import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks(lang):
    return re.findall(rf"```{lang}\n(.*?)```", README.read_text(), re.S)


def test_readme_starts_with_the_two_setup_commands_and_ci_runs_the_second():
    first = README.read_text().split("\n")
    assert first[0] == "```bash"
    commands = _blocks("bash")[0].strip().splitlines()
    assert len(commands) == 2
    assert "jaxhybrid run" in commands[0] and "pytest" in commands[1]
    ci = (README.parent / ".ci" / "run").read_text()
    assert commands[1] in ci


def test_quick_start_runs():
    code = _blocks("python")[0]
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    result = namespace["result"]
    assert float(result.goal_error) < 1e-3
    assert float(result.cost.total) < float(namespace["trace"].cost[0])


def test_your_robot_example_runs(tmp_path, monkeypatch):
    code = _blocks("python")[1]
    assert len(code.strip().splitlines()) <= 15
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert float(namespace["res"].goal_error) < 1e-3 and float(namespace["other"].goal_error) < 1e-3
    assert (tmp_path / "pouring_policy.npz").is_file()
    assert namespace["scores"]["num_folds"] == 15
