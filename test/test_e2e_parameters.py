"""Issue 14.4: an integer for a float parameter is that float, at start and at run time.

`servo_speed_counts_s:=13500` (the README's own value) killed fake_hardware with
InvalidParameterTypeException, and `ros2 param set /rhomorph/fake_hardware loss_rate 0` was
refused. Every node declares its parameters through rhomorph_common.params, so the graph's
nodes are started here with integers for float parameters, and the fake hardware's fault
parameters are set to integers over the parameter service, as `ros2 param set` does.
"""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from rclpy.parameter import Parameter, parameter_value_to_python

from rhomorph_bringup import graph
from test_e2e_support import CONFIG_DIR, Probe, start_node
from ros_testing import ProcessGroup, RosTestNode, wait_for

FLEET = CONFIG_DIR / "three_module.yaml"


def _parameters(ros_node: RosTestNode, node: str, names: list[str]) -> dict[str, object]:
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(ros_node.node, node)  # its service clients live with the test node
    assert client.wait_for_services(timeout_sec=30.0), f"no parameter services of {node}"
    future = client.get_parameters(names)
    wait_for(future.done, 10.0, what=f"{node}'s parameters")
    return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}


def _set(ros_node: RosTestNode, node: str, params: list[Parameter]) -> list[object]:
    from rclpy.parameter_client import AsyncParameterClient

    client = AsyncParameterClient(ros_node.node, node)
    assert client.wait_for_services(timeout_sec=30.0), f"no parameter services of {node}"
    future = client.set_parameters(params)
    wait_for(future.done, 10.0, what=f"{node}'s answer")
    return list(future.result().results)


@pytest.mark.slow
def test_integers_for_float_parameters_at_start_and_at_run_time(processes: ProcessGroup, ros_node: RosTestNode,
                                                                 tmp_path: Path) -> None:
    ports = tmp_path / "ports.json"
    start_node(processes, graph.FAKE_HARDWARE, FLEET, ports=ports,
               overrides={"servo_speed_counts_s": 13500, "camera_noise_mm": 0, "loss_rate": 0})
    wait_for(ports.exists, 30.0, what="the fake hardware's ports file")
    start_node(processes, graph.FLEET, FLEET, ports=ports, overrides={"hello_timeout_s": 5})
    start_node(processes, graph.KINEMATICS, FLEET, overrides={"rate_hz": 10})
    start_node(processes, graph.PLANNER, FLEET, state=tmp_path / "state.yaml",
               overrides={"max_speed": 1, "deadline_margin_s": 3})
    probe = Probe(ros_node, [1, 2, 3])
    probe.wait_server(60.0)
    wait_for(lambda: len(probe.theta) == 3, 30.0, what="θ from the drivers")
    values = _parameters(ros_node, "/rhomorph/fake_hardware", ["servo_speed_counts_s", "loss_rate"])
    assert values == {"servo_speed_counts_s": 13500.0, "loss_rate": 0.0}
    assert all(isinstance(v, float) for v in values.values())
    assert _parameters(ros_node, "/rhomorph/planner", ["max_speed"]) == {"max_speed": 1.0}
    assert _parameters(ros_node, "/rhomorph/kinematics", ["rate_hz"]) == {"rate_hz": 10.0}
    # `ros2 param set /rhomorph/fake_hardware loss_rate 0`: an integer, accepted as 0.0
    results = _set(ros_node, "/rhomorph/fake_hardware", [Parameter("loss_rate", value=0),
                                                         Parameter("garbage_bytes_per_s", value=5)])
    assert [r.successful for r in results] == [True, True], results
    assert _parameters(ros_node, "/rhomorph/fake_hardware", ["garbage_bytes_per_s"]) == {"garbage_bytes_per_s": 5.0}
    # the range still holds for an integer
    bad = _set(ros_node, "/rhomorph/fake_hardware", [Parameter("loss_rate", value=2)])
    assert not bad[0].successful
    assert _parameters(ros_node, "/rhomorph/fake_hardware", ["loss_rate"]) == {"loss_rate": 0.0}
    time.sleep(0.5)
    for name in ("fake_hardware", "fleet", "kinematics", "planner"):
        assert processes.popen(name).poll() is None, processes.log_text(name)
