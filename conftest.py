"""Workspace-wide pytest setup: one ROS_DOMAIN_ID per test session, shared fixtures."""
from __future__ import annotations

import os
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "test"))

from ros_testing import ProcessGroup, RosTestNode  # noqa: E402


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
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo[None]):  # type: ignore[no-untyped-def]
    """Expose each phase's report on the item (for the log dump above)."""
    outcome = yield
    rep = outcome.get_result()
    setattr(item, "rep_" + rep.when, rep)
