"""The drivers' use of the threads: no periodic work on the executor; the latency histogram
the drivers publish in their diagnostics (pure)."""
from __future__ import annotations

import math
from collections.abc import Iterator
from typing import TYPE_CHECKING

import pytest

from rhomorph_driver.link_stats import histogram_quantile, latency_bin, latency_bin_upper_s

if TYPE_CHECKING:
    from rclpy.context import Context


@pytest.fixture
def ros_context() -> Iterator[Context]:
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        yield ctx
    finally:
        ctx.try_shutdown()


def test_latency_histogram_bins_and_pooled_quantile() -> None:
    assert latency_bin(0.0) == 0
    assert latency_bin(49e-6) == 0 and latency_bin(51e-6) == 1
    assert latency_bin(4.99e-3) == 99 and latency_bin(5.0e-3) == 100
    assert latency_bin(5.5e-3) == 100 and latency_bin(6.1e-3) == 101
    assert latency_bin(1.0) == 145 and latency_bin_upper_s(145) == math.inf
    for lat in (1e-5, 3.3e-4, 1.9e-3, 4.97e-3, 7.2e-3, 0.0449):  # a bin's upper edge bounds its values
        b = latency_bin(lat)
        assert lat < latency_bin_upper_s(b)
        assert b == 0 or lat >= latency_bin_upper_s(b - 1)
    # two links pooled: 990 fast commands on one, 10 slow ones on the other
    fast = {latency_bin(3.2e-4): 990}
    slow = {latency_bin(8e-3): 10}
    pooled = {**fast, **slow}
    assert histogram_quantile(pooled, 0.99) == pytest.approx(3.5e-4)
    assert histogram_quantile(pooled, 0.995) == pytest.approx(9e-3)
    assert histogram_quantile(slow, 0.5) == pytest.approx(9e-3)
    assert math.isnan(histogram_quantile({}, 0.99))


def test_driver_nodes_leave_the_executor_without_periodic_work(ros_context: Context) -> None:
    """No timer on a driver node: an executor wake-up walks every entity of every node with the
    GIL held (1.2 ms in a 20-module fleet), and commands waited behind it."""
    from diagnostic_msgs.msg import DiagnosticStatus

    from rhomorph_driver.control import Calibration
    from rhomorph_driver.driver_node import ModuleDriver
    from rhomorph_driver.fleet_process import calibration_overrides
    from rhomorph_driver.link import GatewayLink, LinkConfig

    link = GatewayLink("gw0", ["/dev/null"], LinkConfig(baud=1000000))
    node = ModuleDriver(link, 3, calibration_overrides(Calibration(), 3), context=ros_context)
    try:
        assert list(node.timers) == []
        sent: list[object] = []
        node._diag_pub.publish = sent.append  # what the diagnostics thread would publish
        node.publish_diagnostics()
        assert sent and sent[0].status[0].name == "rhomorph_driver: module_3"
        assert sent[0].status[0].level == DiagnosticStatus.ERROR  # the link never connected
    finally:
        node.destroy_node()
