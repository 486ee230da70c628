"""colcon builds the workspace so that `ros2 run <pkg> <exe>` finds every executable.

`ros2 run` looks up the package prefix in the ament index (AMENT_PREFIX_PATH) and runs
``<prefix>/lib/<pkg>/<exe>``; this test does the same lookup on a fresh build.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from helpers.repo import ROOT

EXECUTABLES = {
    "multicam_common": [],  # the shared names and node plumbing: a library, no executable
    "multicam_sim": ["sim_node", "magnet_driver_node", "lifecycle_manager"],
    "multicam_policy": ["policy_node"],
    "multicam_metrics": ["metrics_node", "recorder", "live_view"],
    "multicam_bringup": ["multicam"],
}


@pytest.fixture(scope="module")
def install_base(tmp_path_factory) -> Path:
    work = tmp_path_factory.mktemp("ws")
    colcon = shutil.which("colcon", path=str(Path(sys.executable).parent)) or "colcon"
    subprocess.run(
        [
            colcon,
            "--log-base",
            str(work / "log"),
            "build",
            "--base-paths",
            str(ROOT / "src"),
            "--build-base",
            str(work / "build"),
            "--install-base",
            str(work / "install"),
        ],
        check=True,
        capture_output=True,
        text=True,
        cwd=work,
    )
    return work / "install"


def test_every_package_has_the_ament_python_layout():
    for package in EXECUTABLES:
        folder = ROOT / "src" / package
        assert (folder / "resource" / package).is_file()
        xml = (folder / "package.xml").read_text()
        assert 'format="3"' in xml and "<build_type>ament_python</build_type>" in xml
        assert f"script_dir=$base/lib/{package}" in (folder / "setup.cfg").read_text()


def test_ros2_run_lookup_finds_every_executable(install_base):
    from ament_index_python.packages import get_package_prefix

    prefixes = [str(install_base / package) for package in EXECUTABLES]
    previous = os.environ.get("AMENT_PREFIX_PATH")
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    try:
        for package, executables in EXECUTABLES.items():
            lib = Path(get_package_prefix(package)) / "lib" / package
            for executable in executables:
                path = lib / executable
                assert path.is_file() and os.access(path, os.X_OK), path
    finally:
        if previous is None:
            os.environ.pop("AMENT_PREFIX_PATH")
        else:
            os.environ["AMENT_PREFIX_PATH"] = previous


def test_installed_multicam_executable_runs(install_base):
    site = next((install_base / "multicam_bringup" / "lib").glob("python3*/site-packages"))
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(site), os.environ.get("PYTHONPATH", "")])
    )
    result = subprocess.run(
        [
            str(install_base / "multicam_bringup" / "lib" / "multicam_bringup" / "multicam"),
            "--help",
        ],
        capture_output=True,
        text=True,
        env=env,
    )
    assert result.returncode == 0, result.stderr
    assert "episode" in result.stdout
