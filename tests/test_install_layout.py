"""`ros2 run` compatibility: colcon-build the ROS packages and check the install layout.

ros2cli cannot be installed on these machines (not on PyPI), so `ros2 run mce_irl_ros <exe>` is
checked through the layout that `colcon build` produces for an ament_python package:
install/<pkg>/lib/<pkg>/<exe> and install/<pkg>/share/ament_index/resource_index/packages/<pkg>.

The repository's ROS files (not .venv/, build/, tests/ ...) are copied into <tmp>/src/mce_irl_ros, the
layout a user gets by cloning the repo into a workspace's src/, and built with
`colcon build --base-paths src src/mce_irl_ros/msg_specs` (colcon does not look for packages inside
a package, so the nested interface package needs the second base path; see README).
The build takes about 15 s on 2 cores (mostly the interface package's C/C++ type support).

Also runnable by hand (`make colcon`): `python tests/test_install_layout.py [--workspace DIR]`.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PKG = "mce_irl_ros"
IFACE_PKG = "mce_irl_interfaces"
PY_DIR = f"lib/python{sys.version_info.major}.{sys.version_info.minor}/site-packages"

# The console scripts this package promises (setup.py entry_points): name -> (module, function).
# The nodes enter through nodes/_entry.py (a quiet Ctrl-C during their imports), which runs
# mce_irl_ros.nodes.<name>.main.
CONSOLE_SCRIPTS = {
    "simulator": ("mce_irl_ros.nodes._entry", "simulator"),
    "demonstrator": ("mce_irl_ros.nodes._entry", "demonstrator"),
    "recorder": ("mce_irl_ros.nodes._entry", "recorder"),
    "learner": ("mce_irl_ros.nodes._entry", "learner"),
    "executor": ("mce_irl_ros.nodes._entry", "executor"),
    "replay": ("mce_irl_ros.nodes._entry", "replay"),
    "foxglove_bridge": ("mce_irl_ros.nodes._entry", "foxglove_bridge"),
    "bag_info": ("mce_irl_ros.cli.bag_tools", "info_main"),
    "bag_repair": ("mce_irl_ros.cli.bag_tools", "repair_main"),
    "bag_check": ("mce_irl_ros.cli.bag_check", "main"),
    "export_demos": ("mce_irl_ros.cli.export_demos", "main"),
    "reward_mean": ("mce_irl_ros.cli.reward_mean", "main"),
    "dds_profile": ("mce_irl_ros.cli.dds_profile", "main"),
    "mce_demo": ("mce_irl_ros.cli.demo", "main"),
}

# What a ROS workspace checkout needs; everything else (.venv, build/, tests/, bench/ ...) stays out.
STAGED = ["package.xml", "setup.py", "setup.cfg", "resource", PKG, "config", "launch", "msg_specs"]
COPY_IGNORE = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info", ".pytest_cache")

BUILD_TIMEOUT_S = 600


class BuildEnvMissing(RuntimeError):
    """A tool the colcon build needs is not installed."""


def _venv_prefix() -> Path:
    return Path(sys.prefix)


def _colcon() -> str:
    exe = _venv_prefix() / "bin" / "colcon"
    if exe.exists():
        return str(exe)
    found = shutil.which("colcon")
    if not found:
        raise BuildEnvMissing("colcon not found (pip install colcon-common-extensions; `make venv` does)")
    return found


def _base_env() -> dict[str, str]:
    prefix = str(_venv_prefix())
    env = dict(os.environ)
    env["VIRTUAL_ENV"] = prefix
    env["PATH"] = f"{prefix}/bin:{env.get('PATH', '')}"
    env["AMENT_PREFIX_PATH"] = prefix
    env["CMAKE_PREFIX_PATH"] = prefix
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.pop("PYTHONPATH", None)
    return env


def stage_workspace(ws: Path) -> Path:
    """Copy the repo's ROS package files into ws/src/mce_irl_ros; return that directory."""
    src = ws / "src" / PKG
    src.mkdir(parents=True, exist_ok=True)
    for name in STAGED:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=COPY_IGNORE, dirs_exist_ok=True)
        elif path.exists():
            shutil.copy2(path, src / name)
        else:
            raise FileNotFoundError(f"{path} is missing from the repository")
    return src


def colcon_build(ws: Path) -> float:
    """Stage and colcon-build the workspace; return the build time in seconds."""
    for tool in ("cmake",):
        if not shutil.which(tool):
            raise BuildEnvMissing(f"{tool} not found (Debian: apt-get install {tool})")
    if not (shutil.which("c++") or shutil.which("g++")):
        raise BuildEnvMissing("no C++ compiler found (Debian: apt-get install g++)")
    colcon = _colcon()
    stage_workspace(ws)
    env = _base_env()
    env["COLCON_HOME"] = str(ws / ".colcon_home")  # ignore any user-level colcon config
    cmd = [
        colcon, "build",
        "--base-paths", "src", f"src/{PKG}/msg_specs",
        "--event-handlers", "console_direct-", "desktop_notification-", "status-", "terminal_title-",
        "--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}",
    ]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, cwd=ws, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    elapsed = time.monotonic() - t0
    if proc.returncode != 0:
        raise AssertionError(
            f"colcon build failed (rc={proc.returncode}) in {ws}:\n"
            f"--- stdout ---\n{proc.stdout[-6000:]}\n--- stderr ---\n{proc.stderr[-6000:]}"
        )
    return elapsed


# ---------------------------------------------------------------------------------------------
# Checks (plain functions raising AssertionError, shared by the tests and by __main__).
# ---------------------------------------------------------------------------------------------

def check_console_scripts(ws: Path) -> None:
    bindir = ws / "install" / PKG / "lib" / PKG
    assert bindir.is_dir(), f"{bindir} missing: setup.cfg must set script_dir/install_scripts"
    for name, (module, func) in CONSOLE_SCRIPTS.items():
        exe = bindir / name
        assert exe.is_file(), f"console script {exe} missing (`ros2 run {PKG} {name}` would fail)"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"
        text = exe.read_text()
        assert text.startswith("#!") and "python" in text.splitlines()[0], f"{exe}: bad shebang"
        # setuptools' `install` writes either a direct import or an entry-point loader by name.
        assert (module in text and func in text) or f"'{name}'" in text, f"{exe} does not run {name}"
    # The entry points the scripts load, as the installed metadata declares them.
    code = (
        "import json, importlib.metadata as md\n"
        "d = md.distribution('mce_irl_ros')\n"
        "eps = {e.name: e.value for e in d.entry_points if e.group == 'console_scripts'}\n"
        "print(json.dumps({'path': str(d.locate_file('')), 'eps': eps}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], cwd=ws, env=_install_env(ws),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, f"reading installed entry points failed:\n{proc.stderr}"
    info = json.loads(proc.stdout.strip().splitlines()[-1])
    assert info["path"].startswith(str(ws / "install" / PKG)), f"metadata found at {info['path']}"
    expected = {name: f"{module}:{func}" for name, (module, func) in CONSOLE_SCRIPTS.items()}
    assert info["eps"] == expected, f"installed console_scripts {info['eps']} != {expected}"


def check_ament_index(ws: Path) -> None:
    share = ws / "install" / PKG / "share"
    marker = share / "ament_index" / "resource_index" / "packages" / PKG
    assert marker.is_file(), f"ament index marker {marker} missing"
    assert (share / PKG / "package.xml").is_file(), "share/mce_irl_ros/package.xml missing"


def check_data_files(ws: Path) -> None:
    share = ws / "install" / PKG / "share" / PKG
    for sub, pattern in (("config", "*.yaml"), ("launch", "*.py")):
        for f in sorted((REPO / sub).glob(pattern)):
            assert (share / sub / f.name).is_file(), f"{sub}/{f.name} not installed to {share / sub}"


def check_python_package(ws: Path) -> None:
    """Every module of the source tree is installed (catches a sub-package without __init__.py)."""
    site = ws / "install" / PKG / PY_DIR
    missing = []
    for f in sorted((REPO / PKG).rglob("*")):
        if "__pycache__" in f.parts or not f.is_file():
            continue
        rel = f.relative_to(REPO)
        is_asset = rel.parts[:3] == (PKG, "tasks", "assets") and f.suffix == ".xml"
        if (f.suffix == ".py" or is_asset) and not (site / rel).is_file():
            missing.append(str(rel))
    assert not missing, (
        f"not installed by colcon (a package dir without __init__.py? an asset outside "
        f"tasks/assets/*.xml?): {missing}"
    )


def _install_env(ws: Path) -> dict[str, str]:
    """The environment `. install/setup.bash` would give, for the two packages built here."""
    env = _base_env()
    inst = ws / "install"
    env["AMENT_PREFIX_PATH"] = f"{inst / PKG}:{inst / IFACE_PKG}:{env['AMENT_PREFIX_PATH']}"
    env["PYTHONPATH"] = f"{inst / PKG / PY_DIR}:{inst / IFACE_PKG / PY_DIR}"
    env["LD_LIBRARY_PATH"] = f"{inst / IFACE_PKG / 'lib'}:{env.get('LD_LIBRARY_PATH', '')}".rstrip(":")
    return env


def check_interfaces(ws: Path) -> None:
    inst = ws / "install" / IFACE_PKG
    marker = inst / "share" / "ament_index" / "resource_index" / "packages" / IFACE_PKG
    assert marker.is_file(), f"{marker} missing"
    assert (inst / "share" / IFACE_PKG / "msg" / "Transition.msg").is_file()
    mod = inst / PY_DIR / IFACE_PKG
    assert (mod / "msg" / "__init__.py").is_file(), f"python module {mod}/msg missing"
    assert (mod / "srv" / "__init__.py").is_file(), f"python module {mod}/srv missing"
    assert list(mod.glob("*rosidl_typesupport_c*.so")), f"compiled type support missing in {mod}"
    code = (
        "import mce_irl_interfaces, mce_irl_ros\n"
        "from mce_irl_interfaces.msg import Transition, EpisodeEvent, RewardModel\n"
        "from mce_irl_interfaces.srv import Reset\n"
        "from rclpy.serialization import serialize_message, deserialize_message\n"
        "t = Transition(episode_id=3, state=[1.0, 2.0], reward=float('nan'), truncated=True)\n"
        "u = deserialize_message(serialize_message(t), Transition)\n"
        "assert u.episode_id == 3 and list(u.state) == [1.0, 2.0] and u.truncated\n"
        "assert EpisodeEvent.END == 1 and Reset.Request().use_seed is False\n"
        "print(mce_irl_interfaces.__file__)\n"
        "print(mce_irl_ros.__file__)\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=ws, env=_install_env(ws), capture_output=True, text=True,
        timeout=120,
    )
    assert proc.returncode == 0, f"import from the colcon install failed:\n{proc.stdout}\n{proc.stderr}"
    iface_file, pkg_file = proc.stdout.strip().splitlines()[-2:]
    assert iface_file.startswith(str(inst)), f"imported {iface_file}, not the colcon-built one"
    assert pkg_file.startswith(str(ws / "install" / PKG)), f"imported {pkg_file}, not the installed one"


CHECKS = [check_console_scripts, check_ament_index, check_data_files, check_python_package,
          check_interfaces]


# ---------------------------------------------------------------------------------------------
# pytest
# ---------------------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Path:
    ws = tmp_path_factory.mktemp("colcon_ws")
    try:
        colcon_build(ws)
    except BuildEnvMissing as exc:
        if os.environ.get("CI"):
            pytest.fail(f"colcon build environment incomplete in CI: {exc}")
        pytest.skip(str(exc))
    return ws


def test_console_scripts_installed_for_ros2_run(workspace: Path) -> None:
    check_console_scripts(workspace)


def test_ament_index_marker(workspace: Path) -> None:
    check_ament_index(workspace)


def test_data_files(workspace: Path) -> None:
    check_data_files(workspace)


def test_all_modules_installed(workspace: Path) -> None:
    check_python_package(workspace)


def test_interfaces_built_and_importable(workspace: Path) -> None:
    check_interfaces(workspace)


def test_setup_py_declares_the_console_scripts() -> None:
    """The promised scripts are exactly what setup.py declares (no build needed)."""
    text = (REPO / "setup.py").read_text()
    for name, (module, func) in CONSOLE_SCRIPTS.items():
        assert f'"{name} = {module}:{func}"' in text, f"setup.py lacks console script {name}"


# ---------------------------------------------------------------------------------------------
# by hand / `make colcon`
# ---------------------------------------------------------------------------------------------

def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workspace", type=Path, help="build here and keep it (default: temp dir, deleted)")
    args = ap.parse_args(argv)
    keep = args.workspace is not None
    ws = args.workspace.resolve() if keep else Path(tempfile.mkdtemp(prefix="mce_irl_colcon_"))
    if keep and (ws / "src").exists():
        shutil.rmtree(ws / "src")
    ws.mkdir(parents=True, exist_ok=True)
    try:
        print(f"colcon workspace: {ws}")
        elapsed = colcon_build(ws)
        print(f"colcon build: OK in {elapsed:.1f} s")
        failed = 0
        for check in CHECKS:
            try:
                check(ws)
                print(f"  ok    {check.__name__}")
            except AssertionError as exc:
                failed += 1
                print(f"  FAIL  {check.__name__}: {exc}")
        print(f"{len(CHECKS) - failed} passed, {failed} failed")
        return 1 if failed else 0
    except (AssertionError, BuildEnvMissing, subprocess.TimeoutExpired) as exc:
        print(f"colcon build: FAILED: {exc}", file=sys.stderr)
        return 1
    finally:
        if not keep:
            shutil.rmtree(ws, ignore_errors=True)


if __name__ == "__main__":
    sys.exit(main())
