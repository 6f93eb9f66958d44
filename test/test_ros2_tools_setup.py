"""The setup of the upstream ros2 tools: built once and cached; and what the tests do without them.

- scripts/ros2_tools.sh run again with nothing changed rebuilds nothing;
- archives at hand but no build: the tool tests FAIL (CI always has the archives: a broken
  setup must never pass as skips);
- neither a sourced Jazzy nor archives: they are skipped and the summary says once which
  tests did not run and why.
The last two run a small pytest session in a subprocess with the tools taken off PATH.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ros_testing import WORKSPACE

TOOL_TEST = "test/test_ros2_tools.py::test_interface_show_reconfigure"
OTHER_TEST = "src/rhomorph_kinematics/test/test_geometry.py::test_printed_eq1_eq2_agree"


def _env_without_ros2(**extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = os.pathsep.join(d for d in env["PATH"].split(os.pathsep)
                                  if not (Path(d) / "ros2").exists())
    env.update(RHOMORPH_ROS_MODE="wheels", **extra)
    return env


def _session(env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "pytest", "-q", TOOL_TEST, OTHER_TEST],
                          cwd=WORKSPACE, env=env, capture_output=True, text=True, timeout=240)


def test_tools_build_is_cached() -> None:
    """With nothing changed, the tools' setup only checks its key: nothing is rebuilt."""
    out = subprocess.run(["scripts/ros2_tools.sh"], cwd=WORKSPACE, capture_output=True, text=True,
                         timeout=120, env=dict(os.environ))
    assert out.returncode == 0, out.stdout + out.stderr
    mode = os.environ.get("RHOMORPH_ROS_MODE")
    if mode == "system":
        assert "using the sourced Jazzy" in out.stdout
        return
    if not os.environ.get("RHOMORPH_ROS2_TOOLS_SRC"):
        assert "no archives" in out.stdout
        return
    prefix = Path(os.environ["RHOMORPH_ROS2_TOOLS_PREFIX"])
    stamp = prefix.parent / ".stamp"
    before = (stamp.stat().st_mtime_ns, (prefix / "bin" / "ros2").stat().st_mtime_ns)
    again = subprocess.run(["scripts/ros2_tools.sh"], cwd=WORKSPACE, capture_output=True,
                           text=True, timeout=120)
    assert "up to date" in out.stdout and "up to date" in again.stdout, out.stdout + again.stdout
    assert "building" not in out.stdout + again.stdout
    assert (stamp.stat().st_mtime_ns, (prefix / "bin" / "ros2").stat().st_mtime_ns) == before
    # the install space is inside .venv (cached with it, git-ignored), never under src/
    assert prefix.is_relative_to((WORKSPACE / ".venv").resolve())
    ignored = subprocess.run(["git", "check-ignore", "-q", ".venv"], cwd=WORKSPACE, check=False)
    assert ignored.returncode == 0


def test_archives_without_a_build_fail_the_tool_tests(tmp_path: Path) -> None:
    archives = os.environ.get("RHOMORPH_ROS2_TOOLS_SRC") or str(tmp_path)
    if not os.environ.get("RHOMORPH_ROS2_TOOLS_SRC"):
        (tmp_path / "ros2cli-0.32.2.tar.gz").write_bytes(b"")  # only its name is looked at here
    p = _session(_env_without_ros2(RHOMORPH_ROS2_TOOLS_SRC=archives,
                                   RHOMORPH_ROS2_TOOLS_PREFIX=str(tmp_path / "no-install")))
    out = p.stdout + p.stderr
    assert p.returncode == 1, out
    assert "1 error" in out and " passed" in out, out
    assert f"ros2 tool tests cannot run: the archives are at {archives}" in out, out
    assert "did NOT run" not in out  # not reported as a skip


def test_no_tools_and_no_archives_skip_and_say_so_once(tmp_path: Path) -> None:
    p = _session(_env_without_ros2(RHOMORPH_ROS2_TOOLS_SRC="",
                                   RHOMORPH_ROS2_TOOLS_PREFIX=str(tmp_path / "no-install")))
    out = p.stdout + p.stderr
    assert p.returncode == 0, out
    assert "1 deselected" in out and " passed" in out and "skipped" not in out, out
    assert out.count("did NOT run") == 1, out
    assert ("1 tests through the real ros2 CLI and launch did NOT run: no `ros2` command: no ROS 2 "
            "Jazzy is sourced and no ../shared/ros2-tools archives were found") in out, out
    assert "test_interface_show_reconfigure" in out.split("did NOT run", 1)[1], out


def test_env_sh_finds_the_archives_and_the_tools() -> None:
    """scripts/env.sh exports where the archives are (CI: ../shared beside the clone) and puts
    the tools built from them on PATH."""
    out = subprocess.run(["bash", "-c", '. scripts/env.sh >/dev/null; echo "$RHOMORPH_ROS2_TOOLS_SRC"; '
                                        'command -v ros2 || true'],
                         cwd=WORKSPACE, capture_output=True, text=True, timeout=60,
                         env={k: v for k, v in os.environ.items()
                              if k in ("RHOMORPH_ROS2_TOOLS_ARCHIVES",) or not k.startswith("RHOMORPH_ROS2")})
    lines = out.stdout.splitlines()
    found = lines[0] if lines else ""
    if os.environ.get("RHOMORPH_ROS_MODE") == "system":
        return
    assert found == (os.environ.get("RHOMORPH_ROS2_TOOLS_SRC") or ""), out.stdout
    if found:
        assert Path(found, "README.md").exists()
        assert len(lines) > 1 and lines[1].endswith("/bin/ros2"), out.stdout
