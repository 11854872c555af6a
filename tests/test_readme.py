"""The README's Python code runs as written (only the training budgets are shortened) and its commands are CI's."""

import pathlib
import re

import pytest

from sb3_pemaddpg import PEMADDPG

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

#: The env steps a README ``learn()`` is cut to: enough for updates to run (``learning_starts`` is 128).
SHORT_BUDGET = 300


def python_blocks(markdown: str) -> list[str]:
    """The ```` ```python ```` blocks of a Markdown text, in order."""
    return re.findall(r"^```python\n(.*?)^```$", markdown, flags=re.DOTALL | re.MULTILINE)


def test_the_readme_has_python_blocks():
    assert len(python_blocks(README)) >= 3
    assert python_blocks("text\n```python\nx = 1\n```\n") == ["x = 1\n"]


@pytest.mark.slow
def test_the_readme_python_blocks_run_in_order(tmp_path, monkeypatch):
    """Every block, in one namespace as a reader pastes them, in an empty folder; ``learn`` budgets shortened."""
    learn = PEMADDPG.learn
    budgets = []

    def short_learn(self, total_timesteps=None, *args, **kwargs):
        budgets.append(total_timesteps)
        return learn(self, SHORT_BUDGET, *args, **kwargs)

    monkeypatch.setattr(PEMADDPG, "learn", short_learn)  # MADDPG inherits it
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    for number, block in enumerate(python_blocks(README), 1):
        try:
            exec(compile(block, f"README.md python block {number}", "exec"), namespace)
        except Exception as error:
            raise AssertionError(f"README python block {number} fails:\n{block}") from error
    assert budgets, "no README block trains"


def test_ci_runs_the_readme_commands():
    """``.ci/run`` installs with the README's two install commands and runs its test command, verbatim."""
    ci = (ROOT / ".ci" / "run").read_text()
    commands = re.findall(r"^```bash\n(pip install .*?)\n```$", README, flags=re.MULTILINE)
    install_and_test = [c for c in commands if "pytest" in c]
    assert len(install_and_test) == 1, commands
    for command in install_and_test[0].split(" && "):
        assert command in ci, f".ci/run does not run the README's {command!r}"
