"""Workspace-wide pytest setup: one ROS_DOMAIN_ID per test session, shared fixtures."""
from __future__ import annotations

import os
import sys
from collections.abc import Generator, Iterator
from pathlib import Path
from typing import Any

import pluggy
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "test"))

from ros_testing import ProcessGroup, RosTestNode  # noqa: E402

# A hang in C with the GIL held (pytest-timeout's signal cannot end it) ends the run instead.
pytest_plugins = ("hang_watchdog",)


def pytest_configure(config: pytest.Config) -> None:
    """Isolate this session's DDS traffic before anything imports rclpy."""
    if "RHOMORPH_TEST_DOMAIN_ID" in os.environ:
        os.environ["ROS_DOMAIN_ID"] = os.environ["RHOMORPH_TEST_DOMAIN_ID"]
    else:
        # The same flock'd claim the demo uses, so tests and demos never share a domain.
        from rhomorph_bringup.supervisor import claim_private_domain

        os.environ.pop("RHOMORPH_KEEP_DOMAIN", None)
        claim_private_domain()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.setdefault("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp")
    os.environ["MPLBACKEND"] = "Agg"


def pytest_report_header(config: pytest.Config) -> str:
    """Say which domain this session uses."""
    return f"ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID')} RMW={os.environ.get('RMW_IMPLEMENTATION')}"


@pytest.fixture
def processes(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[ProcessGroup]:
    """Processes started by a test; all stopped at teardown, logs shown on failure."""
    group = ProcessGroup(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()
        rep = getattr(request.node, "rep_call", None)
        if rep is not None and rep.failed:
            print(group.dump_logs())


@pytest.fixture
def ros_node() -> Iterator[RosTestNode]:
    """A spinning rclpy test node in its own context."""
    node = RosTestNode()
    try:
        yield node
    finally:
        node.close()


@pytest.hookimpl(tryfirst=True, hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]
                              ) -> Generator[None, pluggy.Result[pytest.TestReport], None]:
    """Expose each phase's report on the item (for the log dump above)."""
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)


# ------------------------------------------------------------ the real ros2 tools
_TOOL_TESTS_NOT_RUN: list[str] = []
_TOOLS_USED = False


@pytest.fixture(scope="session")
def ros2_tools() -> Iterator[Any]:
    """The `ros2` CLI and launch (test/ros2_cli.py). Missing with the archives at hand: the
    setup is broken, FAIL. Missing without them (a fresh clone outside CI): skip, and the
    summary names the tests once. No ros2 daemon is left behind for this session's domain."""
    from ros2_cli import no_daemon_left, start_daemon, tools_status

    global _TOOLS_USED
    status = tools_status()
    if not status.usable:
        if status.archives:
            pytest.fail(f"ros2 tool tests cannot run: {status.reason}", pytrace=False)
        pytest.skip(f"ros2 tool tests not run: {status.reason}")
    _TOOLS_USED = True
    # One ros2 daemon for this session, on this session's domain (claimed exclusively, so no
    # other session talks to it): the verbs without --no-daemon and `node list`/`param set`
    # use its discovered graph instead of discovering afresh per call. A stale one (from a
    # killed session on this domain) is stopped first; ours is stopped at the end.
    no_daemon_left()
    start_daemon()
    try:
        yield status
    finally:
        no_daemon_left()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Without any ros2 tools and without the archives to build them, the tests that need
    them are deselected (the summary names them once); with the archives, they stay and fail."""
    tool_tests = [it for it in items if "ros2_tools" in getattr(it, "fixturenames", ())]
    if not tool_tests:
        return
    from ros2_cli import tools_status

    status = tools_status()
    if status.usable or status.archives:
        return
    _TOOL_TESTS_NOT_RUN.extend(it.nodeid for it in tool_tests)
    config.hook.pytest_deselected(items=tool_tests)
    items[:] = [it for it in items if it not in tool_tests]


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Say once, plainly, which tool tests did not run and why."""
    if not _TOOL_TESTS_NOT_RUN:
        return
    from ros2_cli import tools_status

    tr = terminalreporter
    tr.section("ros2 tools", sep="-")
    tr.write_line(f"{len(_TOOL_TESTS_NOT_RUN)} tests through the real ros2 CLI and launch did NOT "
                  f"run: {tools_status().reason}.")
    tr.write_line("Everything else ran. Not run: " + ", ".join(_TOOL_TESTS_NOT_RUN))
