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


def readme_paths(markdown: str) -> set[str]:
    """The repository paths a Markdown text links to or names in a command: links, ``results/...`` and ``docs/...``."""
    links = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", markdown)
    named = re.findall(r"(?<![\w/.])((?:results|docs)/[\w./-]+\.\w+)", markdown)
    return {path for path in links + named if "://" not in path}


def test_the_readme_paths_exist():
    """Every file the README links to or names (the committed policy, the docs pages, LICENSE, ...) is there."""
    example = "[a](docs/x.md#h) `results/p/m.zip` [b](https://e.org/y.md)"
    assert readme_paths(example) == {"docs/x.md", "results/p/m.zip"}
    paths = readme_paths(README)
    assert "docs/index.md" in paths and any(path.startswith("results/") for path in paths)
    missing = sorted(path for path in paths if not (ROOT / path).exists())
    assert not missing, f"the README names files that do not exist: {missing}"


@pytest.mark.slow
def test_the_quick_start_flies_the_committed_policy(tmp_path):
    """The quick start's ``zoo/evaluate.py --model ...`` line, as written, in an empty folder: metrics and a GIF."""
    import shlex
    import subprocess
    import sys

    lines = [line for line in README.splitlines() if line.startswith("python zoo/evaluate.py --model ")]
    assert len(lines) == 1, lines
    argv = shlex.split(lines[0])
    assert argv[-2] == "--output-dir", argv
    argv[1] = str(ROOT / argv[1])
    argv[argv.index("--model") + 1] = str(ROOT / argv[argv.index("--model") + 1])
    done = subprocess.run([sys.executable, *argv[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    assert "MCR (mission completion rate, %)" in done.stdout
    out = tmp_path / argv[-1]
    assert (out / "eval_metrics.json").is_file() and list(out.glob("*.gif")), sorted(out.iterdir())


def _readme_python_commands(prefix: str) -> list[list[str]]:
    """The ``python zoo/...`` commands of the README's bash lines that contain ``prefix``, split at ``&&``."""
    import shlex

    commands = []
    for line in README.splitlines():
        if prefix in line and not line.startswith("`"):
            for part in line.split("&&"):
                argv = shlex.split(part)
                if argv[:1] == ["python"] and argv[1].startswith("zoo/"):
                    commands.append(argv)
    return commands


@pytest.mark.slow
def test_the_quick_start_trains_and_exports_the_committed_policy_to_onnx(tmp_path):
    """The quick start's training (its budget cut: 4 000 steps are minutes), then its ONNX export of the committed
    policy and the ONNX flight, as written in the README, in an empty folder."""
    import json
    import subprocess
    import sys

    (train,) = _readme_python_commands("python zoo/train.py --algo pemaddpg --env urban_inspection_v2 -n 4000")
    export, fly = _readme_python_commands('pip install -e ".[deploy]" && python zoo/export.py')
    train[train.index("-n") + 1] = "300"
    train[train.index("learning_starts:1000")] = "learning_starts:100"
    export[export.index("--model") + 1] = str(ROOT / export[export.index("--model") + 1])
    outputs = []
    for argv in (train, export, fly):
        argv[1] = str(ROOT / argv[1])
        done = subprocess.run([sys.executable, *argv[1:]], cwd=tmp_path, capture_output=True, text=True, timeout=600)
        assert done.returncode == 0, " ".join(argv) + "\n" + done.stdout + done.stderr
        outputs.append(done.stdout)
    assert list((tmp_path / "logs" / "pemaddpg").glob("urban_inspection_v2_1/urban_inspection_v2.zip"))
    written = export[export.index("-o") + 1]
    assert (tmp_path / written).is_file() and f"wrote {written}" in outputs[1], outputs[1]
    (metrics_file,) = (tmp_path / "logs" / "evaluations").glob("*/eval_metrics.json")
    metrics = json.loads(metrics_file.read_text())
    # The committed policy flies its missions through ONNX as through torch (5 of 5 in the README's text).
    assert metrics["aggregate"]["MCR"] >= 80, outputs[2]
