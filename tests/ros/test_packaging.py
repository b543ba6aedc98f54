"""The repo as an ament_python package: colcon build into a temporary workspace, a pip
install into a temporary prefix, and the install trees checked the way `ros2 run`
resolves an executable (ament index -> package prefix -> lib/<pkg>/<exe>)."""
from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

from .conftest import REPO, VENV_BIN

pytestmark = pytest.mark.ros

PKG, EXE = "ros_driveline", "driveline_node"
SOURCES = ["pyproject.toml", "setup.py", "setup.cfg", "package.xml", "README.md", "resource", "launch",
           "config", "urdf", "ros_driveline", "sim_core", "can_bridge"]


def _copy_sources(dst: Path) -> Path:
    dst.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc")
    for name in SOURCES:
        src = REPO / name
        if src.is_dir():
            shutil.copytree(src, dst / name, ignore=ignore)
        elif src.exists():
            shutil.copy2(src, dst / name)
        elif name == "README.md":
            (dst / name).write_text("ros_driveline\n")
    return dst


def _resolve(prefix_path: str, env: dict) -> Path:
    """What `ros2 run ros_driveline driveline_node` runs, found through ament_index_python."""
    code = ("import os, sys; from ament_index_python.packages import get_package_prefix; "
            f"p = get_package_prefix({PKG!r}); print(p)")
    e = dict(env, AMENT_PREFIX_PATH=prefix_path)
    out = subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True, timeout=60, cwd="/")
    assert out.returncode == 0, out.stderr
    prefix = Path(out.stdout.strip().splitlines()[-1])
    exe = prefix / "lib" / PKG / EXE
    assert exe.is_file() and os.access(exe, os.X_OK), exe
    return exe


def _check_share(prefix: Path) -> None:
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PKG).is_file()
    assert (prefix / "share" / PKG / "package.xml").is_file()
    assert (prefix / "share" / PKG / "launch" / "driveline.launch.py").is_file()
    assert (prefix / "share" / PKG / "config" / "driveline_params.yaml").is_file()
    assert (prefix / "share" / PKG / "urdf" / "driveline.urdf").is_file()


def _run_help(exe: Path, env: dict, cwd: Path) -> str:
    out = subprocess.run([str(exe), "--help"], env=env, capture_output=True, text=True, timeout=60, cwd=str(cwd))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "driveline_node" in out.stdout and "publish_rate_hz" in out.stdout
    return out.stdout


def test_colcon_lists_ament_python():
    out = subprocess.run([str(VENV_BIN / "colcon"), "list", "--base-paths", str(REPO)], capture_output=True,
                         text=True, timeout=60, cwd=str(REPO))
    assert out.returncode == 0, out.stderr
    rows = [ln.split("\t") for ln in out.stdout.splitlines() if ln.startswith(PKG + "\t")]
    assert rows and rows[0][2] == "(ros.ament_python)", out.stdout


def test_colcon_build_install_layout(tmp_path, ros_env, start_node):
    ws = tmp_path / "ws"
    _copy_sources(ws / "src" / PKG)
    env = dict(ros_env, PATH=f"{VENV_BIN}{os.pathsep}{ros_env.get('PATH', '')}")
    out = subprocess.run([str(VENV_BIN / "colcon"), "build", "--base-paths", "src"], cwd=ws, env=env,
                         capture_output=True, text=True, timeout=240)
    assert out.returncode == 0, out.stdout + out.stderr
    prefix = ws / "install" / PKG
    _check_share(prefix)
    exe = _resolve(str(prefix), env)
    assert exe == prefix / "lib" / PKG / EXE
    site = prefix / "lib" / f"python{sys.version_info[0]}.{sys.version_info[1]}" / "site-packages"
    assert (site / PKG / "node.py").is_file() and (site / "sim_core" / "data" / "reference_vehicle.yaml").is_file()
    # run it the way a sourced workspace does: its site-packages first on the path
    run_env = dict(env, PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix))
    where = subprocess.run([sys.executable, "-c", "import ros_driveline; print(ros_driveline.__file__)"],
                           env=run_env, capture_output=True, text=True, timeout=60, cwd=str(tmp_path))
    assert where.stdout.strip().startswith(str(site)), where.stdout + where.stderr
    _run_help(exe, run_env, tmp_path)
    node = start_node(exe=str(exe), env=run_env, cwd=str(tmp_path))
    assert node.alive()


def test_pip_install_gives_working_command(tmp_path, ros_env, start_node):
    src = _copy_sources(tmp_path / "src")
    prefix = tmp_path / "prefix"
    out = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation", "--ignore-installed",
                          "--no-compile", "--prefix", str(prefix), str(src)], capture_output=True, text=True,
                         timeout=240, cwd=tmp_path)
    assert out.returncode == 0, out.stdout + out.stderr
    _check_share(prefix)
    cmd = prefix / "bin" / EXE
    assert cmd.is_file() and os.access(cmd, os.X_OK)
    purelib = sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)})
    env = dict(ros_env, PYTHONPATH=purelib, AMENT_PREFIX_PATH=str(prefix))
    exe = _resolve(str(prefix), env)  # lib/ros_driveline/driveline_node: the forwarding script
    assert exe.read_text().startswith("#!/bin/sh")
    _run_help(exe, env, tmp_path)
    node = start_node(exe=str(exe), env=env, cwd=str(tmp_path))
    assert node.alive()
    node.p.send_signal(signal.SIGINT)
    assert node.wait(timeout=10) == 0
    node_cmd = start_node(exe=str(cmd), env=env, cwd=str(tmp_path))  # and the console script itself
    assert node_cmd.alive()


def test_editable_venv_gets_the_layout_ros2_run_resolves(tmp_path, ros_env):
    """The README's .venv is an editable install (no data files): tools/ament_layout.py
    (run by tools/venv.sh) adds them, so AMENT_PREFIX_PATH=<venv> makes `ros2 run` work."""
    venv = tmp_path / "venv"
    (venv / "bin").mkdir(parents=True)
    (venv / "bin" / EXE).symlink_to(VENV_BIN / EXE)  # the editable install's console script
    out = subprocess.run(["python3", str(REPO / "tools" / "ament_layout.py"), str(venv)], capture_output=True,
                         text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    _check_share(venv)
    env = dict(ros_env, AMENT_PREFIX_PATH=str(venv))
    exe = _resolve(str(venv), env)
    _run_help(exe, env, tmp_path)
    # idempotent, and the venv of this test run has it too (tools/venv.sh ran it)
    assert subprocess.run(["python3", str(REPO / "tools" / "ament_layout.py"), str(venv)]).returncode == 0
    if (Path(sys.prefix) / "share" / PKG).exists():
        _check_share(Path(sys.prefix))
