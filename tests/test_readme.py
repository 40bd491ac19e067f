"""The README's two quick-start commands stay true: CI runs exactly the README's test command."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _commands():
    text = (ROOT / "README.md").read_text()
    quick = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return [b.split("\n", 1)[1].strip() for b in quick.split("```bash")[1:]]


def test_readme_has_two_commands_and_ci_runs_the_test_one():
    cmds = [c.split("```")[0].strip() for c in _commands()]
    assert len(cmds) == 2
    run_cmd, test_cmd = cmds
    assert "evolution.run --algo neat --dict fd" in run_cmd and "pip install" in run_cmd
    assert "pytest" in test_cmd and "pip install" in test_cmd
    assert test_cmd in (ROOT / ".ci" / "run").read_text()
