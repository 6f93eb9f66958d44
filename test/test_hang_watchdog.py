"""test/hang_watchdog.py ends a pytest run whose test hangs in C with the GIL held.

The hang is made the way Fast DDS made it: the main thread blocks on a mutex inside a C call
that keeps the GIL (ctypes.PyDLL), so pytest-timeout's SIGALRM handler can never run. Here a
pthread mutex that the thread already holds is locked again: it never returns, not even on a
signal (pthread_mutex_lock restarts after EINTR).
"""
from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

HANGING_TEST = '''
import ctypes
import pathlib

def test_hangs_in_c_with_the_gil_held():
    pathlib.Path("hanging").touch()
    libc = ctypes.PyDLL(None)  # PyDLL: the GIL stays held during the call
    mutex = ctypes.create_string_buffer(64)  # zeroed: PTHREAD_MUTEX_INITIALIZER (glibc)
    assert libc.pthread_mutex_lock(mutex) == 0
    libc.pthread_mutex_lock(mutex)  # a normal mutex locked twice: blocks for good

def test_never_reached():
    pass
'''

PLUGIN_DIR = Path(__file__).resolve().parent


def _run(tmp_path: Path, *extra: str) -> subprocess.CompletedProcess[str]:
    (tmp_path / "test_hang.py").write_text(HANGING_TEST)
    log = tmp_path / "watchdog.txt"
    env = dict(os.environ, PYTHONPATH=f"{PLUGIN_DIR}{os.pathsep}{os.environ.get('PYTHONPATH', '')}",
               RHOMORPH_WATCHDOG_GRACE_S="2")
    with log.open("w") as dump:
        env["RHOMORPH_WATCHDOG_FD"] = str(dump.fileno())
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-p", "hang_watchdog", "-p", "no:cacheprovider",
             "--timeout=1", "-q", "--rootdir", str(tmp_path), str(tmp_path / "test_hang.py"),
             *extra],
            cwd=tmp_path, env=env, pass_fds=(dump.fileno(),), capture_output=True, text=True,
            timeout=120)
    return proc


def test_a_test_that_hangs_in_c_with_the_gil_held_ends_the_run_with_its_stacks(tmp_path: Path
                                                                              ) -> None:
    proc = _run(tmp_path)
    dump = (tmp_path / "watchdog.txt").read_text()
    assert (tmp_path / "hanging").exists(), (proc.stdout, proc.stderr)
    assert proc.returncode == 1, (proc.returncode, proc.stdout, proc.stderr)
    # pytest-timeout (1 s) could not end it: the watchdog did, at 1 + 2 s, with the stack.
    assert "Timeout (0:00:03)!" in dump, dump
    assert "test_hangs_in_c_with_the_gil_held" in dump and "test_hang.py" in dump, dump
    assert "passed" not in proc.stdout  # the run ended there: the next test never ran


def test_without_the_plugin_the_same_test_outlives_pytest_timeout(tmp_path: Path) -> None:
    """The control: the hang is real (pytest-timeout alone does not end it)."""
    (tmp_path / "test_hang.py").write_text(HANGING_TEST)
    proc = subprocess.Popen(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "--timeout=1", "-q",
         "--rootdir", str(tmp_path), str(tmp_path / "test_hang.py")],
        cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60.0
        while not (tmp_path / "hanging").exists():
            assert proc.poll() is None and time.monotonic() < deadline, "never reached the hang"
            time.sleep(0.1)
        time.sleep(6.0)  # well past pytest-timeout's 1 s (and the plugin's 3 s, were it loaded)
        assert proc.poll() is None, "pytest-timeout ended a hang with the GIL held"
    finally:
        proc.kill()
        proc.wait()
