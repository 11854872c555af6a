"""The built wheel works without the repository: its packages, their data and the torch-free ONNX runtime."""

import pathlib
import shutil
import subprocess
import sys
import sysconfig
import textwrap
import venv
import zipfile

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]

#: Run by the wheel's venv from an empty folder: every package comes from the wheel, py.typed ships, and the
#: ONNX runtime imports without torch or Stable-Baselines3.
CHECK = textwrap.dedent(
    """
    import pathlib, sys
    venv = pathlib.Path(sys.prefix).resolve()
    from sb3_pemaddpg.deploy.onnx_policy import OnnxPolicy
    assert "torch" not in sys.modules and "stable_baselines3" not in sys.modules, "the ONNX runtime imported torch"
    import onnxruntime, sb3_pemaddpg, urban_uav, pemaddpg_zoo
    from sb3_pemaddpg import PEMADDPG
    from urban_uav import urban_inspection_v2
    for module in (sb3_pemaddpg, urban_uav, pemaddpg_zoo):
        path = pathlib.Path(module.__file__).resolve()
        assert venv in path.parents, f"{module.__name__} imported from {path}, not from the wheel"
    assert (pathlib.Path(sb3_pemaddpg.__file__).parent / "py.typed").is_file(), "py.typed is not in the wheel"
    urban_inspection_v2.parallel_env().reset(seed=0)
    print("wheel ok", sb3_pemaddpg.__version__)
    """
)


@pytest.mark.slow
def test_the_wheel_installs_into_an_empty_venv_and_imports_without_the_repo(tmp_path):
    # Built from a copy of the files git would commit: setuptools builds in place, and a stale build/ of
    # this checkout would put in the wheel what pyproject.toml no longer lists.
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        check=True,
        capture_output=True,
        text=True,
        cwd=ROOT,
    ).stdout.split("\0")
    source = tmp_path / "source"
    for name in filter(None, files):
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    dist = tmp_path / "dist"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(dist), str(source)]
    subprocess.run(build, check=True, capture_output=True, text=True, cwd=tmp_path)
    (wheel,) = dist.glob("sb3_pemaddpg-*.whl")
    # The installed zoo is the zoo only: the paper's pipeline (zoo/paper/) and the benchmarks (zoo/benchmarks/)
    # are scripts beside it, not in the wheel.
    modules = {pathlib.PurePosixPath(name).stem for name in zipfile.ZipFile(wheel).namelist() if name.endswith(".py")}
    scripts = {path.stem for folder in ("paper", "benchmarks") for path in (ROOT / "zoo" / folder).glob("*.py")}
    assert {"episodes", "evaluate"} <= modules and {"compare", "sensitivity", "bench_env"} <= scripts
    assert not modules & scripts, f"the wheel holds {sorted(modules & scripts)} of zoo/paper or zoo/benchmarks"

    env_dir = tmp_path / "venv"
    venv.create(env_dir, with_pip=True)
    python = env_dir / "bin" / "python"
    subprocess.run(
        [python, "-m", "pip", "install", "--no-deps", "--no-index", str(wheel)], check=True, capture_output=True
    )
    # The dependencies come from this test's environment, after the venv's own packages. A path in a .pth
    # file is added as it is: the .pth files in it (this checkout's editable install) are not run.
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    (pathlib.Path(site) / "test_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")

    empty = tmp_path / "empty"
    empty.mkdir()
    result = subprocess.run([python, "-I", "-c", CHECK], capture_output=True, text=True, cwd=empty)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.startswith("wheel ok")
