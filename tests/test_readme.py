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
    result, trace = namespace["result"], namespace["trace"]
    assert float(result.goal_error) < 1e-3
    assert float(result.cost.total) < float(trace.cost[0]) and float(trace.cost[-1]) < float(trace.cost[0])
    assert float(result.ik_goal_error) < 1e-3  # the IK pass at theta* still reaches the goal


def test_your_robot_example_runs(tmp_path, monkeypatch):
    code = _blocks("python")[1]
    assert len(code.strip().splitlines()) <= 15
    monkeypatch.chdir(tmp_path)
    namespace = {}
    exec(compile(code, "README.md", "exec"), namespace)
    assert float(namespace["res"].goal_error) < 1e-3 and float(namespace["other"].goal_error) < 1e-3
    assert (tmp_path / "pouring_policy.npz").is_file()
    assert namespace["scores"]["num_folds"] == 15


def test_readme_is_a_short_users_page_without_issue_numbers():
    text = README.read_text()
    assert len(text.splitlines()) <= 200
    assert not re.search(r"\bissues? ?#?\d+", text, re.I)
    assert "<!-- methods-table -->" in text and "<!-- /methods-table -->" in text
    table = text.split("<!-- methods-table -->")[1].split("<!-- /methods-table -->")[0]
    for method in ("fusion", "hybrid", "hybrid_residual", "theta0", "joint_prior", "joint_dmp0"):
        assert f"`{method}`" in table
    # every term of the methods table is defined before the table
    before = text.split("<!-- methods-table -->")[0]
    assert "**E_q**" in before and "**E_g**" in before


def _nav_pages(node):
    if isinstance(node, str):
        yield node
    elif isinstance(node, list):
        for item in node:
            yield from _nav_pages(item)
    elif isinstance(node, dict):
        for value in node.values():
            yield from _nav_pages(value)


def test_every_docs_page_named_in_mkdocs_yml_exists_and_has_no_issue_numbers():
    import yaml

    root = README.parent
    config = yaml.safe_load((root / "mkdocs.yml").read_text())
    pages = list(_nav_pages(config["nav"]))
    assert "index.md" in pages and any(p.startswith("api/") for p in pages)
    for page in pages:
        path = root / config.get("docs_dir", "docs") / page
        assert path.is_file(), page
        assert not re.search(r"\bissues? ?#?\d+", path.read_text(), re.I), page
    for relative in re.findall(r"\]\((docs/[^)#]+)", README.read_text()):
        assert (root / relative).exists(), relative
