"""Every rejection reason, produced by a goal built to trigger it, across processes.

The planner proves the goal on the model before anything moves: each goal below is
aborted with its own code and a message naming the step and the modules, and the test's
probe (subscribed to every module's servo_command and magnet_command) sees no command.

The fleet's fake hardware and drivers run while the goals are sent, so a planner that
skipped the dry run would find every module alive and command it; and a valid goal at the
end, on the same graph, shows that the probe does see this planner's commands.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from ros_testing import ProcessGroup, RosTestNode, wait_for
from test_e2e_support import Probe, connections, settle, start_hardware, start_planner, write_fleet

THREE = ({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1, 3: 1})
A = ([2, 1, 3, 0], [1, 2, 3, 3])

CASES = {
    # name: (fleet cells, orientations, goal pairs, extra goal fields, code, words in the message)
    "invalid_empty": (THREE, [], {}, "INVALID_GOAL", ["no connect/disconnect pairs"]),
    "invalid_speed": (THREE, [A], {"max_speed": 50.0}, "INVALID_GOAL", ["max_speed"]),
    "unknown_module": (THREE, [([2, 1, 9, 0], A[1])], {}, "UNKNOWN_MODULE", ["step 1", "M9"]),
    "unknown_edge_range": (THREE, [([2, 7, 3, 0], A[1])], {}, "UNKNOWN_EDGE", ["step 1", "M2", "7"]),
    "unknown_edge_not_latched": (THREE, [(A[0], [2, 0, 3, 2])], {}, "UNKNOWN_EDGE",
                                 ["step 1", "M2 P0 – M3 P2", "not a latched"]),
    "unknown_edge_step_two": (THREE, [A, A], {}, "UNKNOWN_EDGE", ["step 2", "M2 P1 – M3 P0",
                                                                    "already latched"]),
    "would_split": (({1: (0, 0), 2: (1, 0), 3: (0, 1), 4: (2, 0)}, {2: 1, 3: 1}),
                    [(A[0], [2, 0, 4, 3])], {}, "WOULD_SPLIT", ["step 1", "M2 P0 – M4 P3", "split"]),
    "unreachable": (({1: (0, 0), 2: (1, 0), 3: (2, 0)}, {}), [([1, 2, 3, 2], [1, 1, 2, 3])], {},
                    "UNREACHABLE", ["step 1", "M1 P2 – M3 P2"]),
    # edges that meet only when both rhombi are flat (θ = 0°): no module has that θ, so the
    # connect is UNREACHABLE (issue 17.7: it was THETA_OUT_OF_RANGE with impossible θ values)
    "cannot_meet_flat": (({1: (0, 0), 2: (0, 1)}, {}), [([1, 1, 2, 3], [1, 2, 2, 0])], {},
                         "UNREACHABLE", ["step 1", "M1 P1 – M2 P3", "cannot meet at any θ"]),
    "cannot_meet_negative": (({1: (0, 0), 2: (1, 0), 3: (0, 1)}, {2: 1, 3: 1}),
                             [([2, 0, 3, 2], [1, 1, 2, 2])], {}, "UNREACHABLE",
                             ["step 1", "M2 P0 – M3 P2", "cannot meet at any θ", "-60.0°"]),
    "collision": (({1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 2)}, {}),
                  [([4, 1, 5, 0], [1, 1, 4, 3])], {}, "COLLISION", ["step 1", "M4 and M5", "collide"]),
    "torque_insufficient": (({1: (0, 0), 2: (0, 1), 3: (0, 2), 4: (1, 0), 5: (1, 1)}, {}),
                            [([3, 1, 5, 2], [2, 2, 3, 0])], {}, "TORQUE_INSUFFICIENT",
                            ["step 1", "M3", "45.0°"]),
}


@pytest.mark.slow
def test_every_rejection_reason_moves_nothing(processes: ProcessGroup, ros_node: RosTestNode,
                                              tmp_path: Path) -> None:
    from rhomorph_kinematics.configuration import load_fleet_file
    from rhomorph_msgs.action import Reconfigure

    fleets: dict[tuple, list[str]] = {}
    for name, (fleet, *_rest) in CASES.items():
        key = (tuple(sorted(fleet[0].items())), tuple(sorted(fleet[1].items())))
        fleets.setdefault(key, []).append(name)
    three = (tuple(sorted(THREE[0].items())), tuple(sorted(THREE[1].items())))
    order = [k for k in fleets if k != three] + [three]  # the positive control runs on the last
    probe = Probe(ros_node, range(1, 10))
    verdicts = {}
    for n, key in enumerate(order):
        path = write_fleet(tmp_path / f"fleet{n}.yaml", dict(key[0]), dict(key[1]))
        start_hardware(processes, path, tmp_path, tag=str(n))
        start_planner(processes, path, tmp_path / f"state{n}.yaml", name=f"planner{n}")
        want = {tuple(c.as_list()) for c in load_fleet_file(path).connections}
        # this planner's own configuration (not a late message of the previous one)
        wait_for(lambda: probe.configuration is not None
                 and connections(probe.configuration) == want, 30.0, what=f"planner{n}")
        probe.wait_server()
        probe.wait_live(dict(key[0]))  # every module of this fleet is up and reporting
        before = probe.commands()
        for name in fleets[key]:
            _, pairs, extra, code, words = CASES[name]
            goal = probe.goal(pairs, **extra)
            result = probe.result(probe.send(goal), 30.0)
            verdicts[name] = result
            assert not result.success, name
            assert result.error_code == getattr(Reconfigure.Result, f"ERROR_{code}"), (
                name, result.error_code, result.error_msg)
            for w in words:
                assert w in result.error_msg, (name, w, result.error_msg)
            assert result.steps_executed == 0
            assert len(result.final_configuration.modules) == len(key[0])
        settle(0.5)
        assert probe.commands() == before, (fleets[key], probe.servo, probe.magnet)
        if key == three:
            # positive control: the same graph, a goal it accepts, commands on the probe
            ok = probe.run([A], 90.0)
            assert ok.success, (ok.error_code, ok.error_msg)
            assert probe.commands() > before
        for proc in (f"planner{n}", f"fleet{n}", f"fake_hardware{n}"):
            processes.stop(proc)
    assert set(verdicts) == set(CASES)
