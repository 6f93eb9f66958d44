"""A pytest plugin that bounds a hang no Python code can end.

pytest-timeout ends a test that runs too long with a signal (SIGALRM), whose Python handler
runs only when the main thread gets the GIL back. A thread stuck in C *holding* the GIL never
gives it back: a fresh-clone run beside a CPU hog hung for good in Fast DDS 2.14.5 (the test
process's main thread in __rmw_destroy_client -> DataReaderImpl::stop ->
EDPSimple::removeLocalReader -> intraprocess delivery -> PDP::removeReaderProxyData, waiting
for the PDP mutex with the GIL held), and CI would have waited until its own limit.

faulthandler's watchdog is a C thread that needs no GIL: armed around every test (setup, call
and teardown, with that test's pytest-timeout plus RHOMORPH_WATCHDOG_GRACE_S, default 120 s),
it writes every thread's Python stack and ends the process with exit code 1 (a red run, not a
hung one). One more timer covers the interpreter's own exit (rclpy's atexit shutdowns).

The dump goes to the file descriptor named by RHOMORPH_WATCHDOG_FD (scripts/run_tests.sh
passes the terminal's stderr as fd 3: pytest's output capture has fd 2 redirected into a
temporary file that is lost when the process ends this way), else to fd 2.
"""
from __future__ import annotations

import faulthandler
import os
from collections.abc import Generator

import pytest

DEFAULT_GRACE_S = 120.0
EXIT_GRACE_S = 120.0  # for the interpreter's exit after the last test


def _fd() -> int:
    value = os.environ.get("RHOMORPH_WATCHDOG_FD", "")
    if value.isdigit():
        fd = int(value)
        try:
            os.fstat(fd)
            return fd
        except OSError:
            pass
    return 2


def _grace_s() -> float:
    try:
        grace = float(os.environ.get("RHOMORPH_WATCHDOG_GRACE_S", DEFAULT_GRACE_S))
    except ValueError:
        return DEFAULT_GRACE_S
    return grace if grace > 0.0 else DEFAULT_GRACE_S


def limit_s(item: pytest.Item) -> float:
    """The test's pytest-timeout (its marker, else --timeout/ini, else 300 s) + the grace."""
    marker = item.get_closest_marker("timeout")
    timeout: object = None
    if marker is not None:
        timeout = marker.kwargs.get("timeout", marker.args[0] if marker.args else None)
    if timeout is None:
        try:
            timeout = item.config.getoption("timeout")
        except ValueError:  # pytest-timeout not loaded
            timeout = None
    try:
        base = float(timeout) if timeout is not None else 300.0  # type: ignore[arg-type]
    except (TypeError, ValueError):
        base = 300.0
    if base <= 0.0:  # timeout 0: no pytest-timeout for this test; still bound it
        base = 300.0
    return base + _grace_s()


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None
                            ) -> Generator[None, None, None]:
    """Arm the C watchdog for this test's setup, call and teardown."""
    faulthandler.dump_traceback_later(limit_s(item), exit=True, file=_fd())
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


def pytest_unconfigure(config: pytest.Config) -> None:
    """The interpreter's exit (atexit handlers, DDS teardown) gets a bound too; a process that
    exits normally takes the timer with it."""
    faulthandler.dump_traceback_later(EXIT_GRACE_S, exit=True, file=_fd())
