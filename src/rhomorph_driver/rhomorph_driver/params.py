"""Every ROS parameter of the driver, fleet and fake_hardware executables, declared in one place."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node


@dataclass(frozen=True)
class ParamSpec:
    """A parameter: name, default (its type is the parameter's type), description, optional [lo, hi] range."""

    name: str
    default: Any
    description: str
    lo: float | None = None
    hi: float | None = None
    dynamic: bool = False


# Link parameters: `fleet` node (one link per gateway) and the single-module `driver`.
LINK_PARAMS = (
    ParamSpec("fleet_file", "", "fleet YAML (gateways/calibration sections are read by the driver)"),
    ParamSpec("ports_file", "", "JSON gateway name -> port URL written by fake_hardware; overrides the fleet "
                                "file's ports and is re-read on every reconnect (empty: unused)"),
    ParamSpec("port", "", "driver only: comma-separated port candidates (device, glob, pty, socket://h:p); "
                          "overrides the fleet file"),
    ParamSpec("gateways", "", "fleet only: comma-separated gateway names this process serves (empty: all); "
                              "run one fleet process per gateway group to spread the CPU load"),
    ParamSpec("baud", 1000000, "serial baud rate when not given by the fleet file", 9600, 4000000),
    ParamSpec("telemetry_period_ms", 20, "telemetry poll period asked of the gateway [ms] (20 = 50 Hz)", 1, 1000),
    ParamSpec("hello_timeout_s", 5.0, "deadline for the gateway's HELLO after opening the port [s]", 0.2, 60.0),
    ParamSpec("ack_timeout_s", 0.25, "resend a command not acknowledged after this long [s]", 0.01, 5.0),
    ParamSpec("command_timeout_s", 3.0, "give a command up after this long [s]", 0.1, 60.0),
    ParamSpec("ports_wait_s", 10.0, "how long to wait at start for ports_file to appear [s]", 0.0, 120.0),
    ParamSpec("command_rt_priority", 10, "SCHED_FIFO priority of the thread that writes commands (0: normal "
              "scheduling); needs root, CAP_SYS_NICE or an rtprio limit, else it stays normal", 0, 99),
)

# Per-module parameters (one driver node per module).
MODULE_PARAMS = (
    ParamSpec("module_id", 1, "module id N (namespace /rhomorph/module_N)", 1, 65534),
    ParamSpec("zero_offset_count", 0, "AS5600 raw count at θ = 0 (calibration)", 0, 4095),
    ParamSpec("direction", 1, "AS5600 counting direction relative to θ: +1 or -1", -1, 1),
    ParamSpec("counts_per_turn", 4096, "AS5600 counts per turn (count -> angle)", 1, 65536),
    ParamSpec("tolerance_deg", 0.5, "θ target tolerance [deg]", 0.05, 5.0),
    ParamSpec("slack_counts", 1500.0, "expected forward/reverse servo stroke offset (cable slack) [counts]",
              0.0, 10000.0),
    ParamSpec("control_timeout_s", 20.0, "a θ target not reached after this long is reported failed [s]",
              0.5, 600.0),
    ParamSpec("stale_timeout_s", 0.5, "telemetry older than this is stale [s]", 0.02, 60.0),
    ParamSpec("diagnostics_period_s", 0.5, "period of /diagnostics and stale checks [s]", 0.05, 10.0),
    ParamSpec("low_battery_v", 11.1, "battery voltage below which diagnostics warn [V]", 0.0, 15.0),
)

# fake_hardware parameters (Table II defaults); dynamic ones can be changed at run time (fault injection).
SIM_PARAMS = (
    ParamSpec("fleet_file", "", "fleet YAML: modules, connections, root, gateways, calibration"),
    ParamSpec("ports_file", "", "write JSON gateway name -> port URL here (pty slave path or socket://...)"),
    ParamSpec("transport", "pty", "pty (os.openpty per gateway) or tcp (socket server per gateway)"),
    ParamSpec("tcp_port", 0, "tcp: first TCP port (gateway k listens on tcp_port + k); 0 = any free port", 0, 65535),
    ParamSpec("seed", 1, "random seed (noise, loss)", 0, 2 ** 31 - 1),
    ParamSpec("servo_speed_counts_s", 13500.0, "servo speed limit [counts/s] (13500 ≈ 60°/s of θ at 90°)",
              100.0, 200000.0),
    ParamSpec("servo_accel_counts_s2", 40000.0, "servo acceleration limit [counts/s²]", 100.0, 2.0e6),
    ParamSpec("slack_counts", 1500.0, "cable slack: servo backlash between forward and reverse [counts]", 0.0, 5000.0),
    ParamSpec("winch_radius_mm", 5.1, "true winch radius [mm] (nominal 5 mm; the driver assumes 5)", 3.0, 8.0),
    ParamSpec("encoder_noise_counts", 0.5, "AS5600 Gaussian noise σ [counts]", 0.0, 10.0),
    ParamSpec("battery_capacity_ah", 2.0, "battery capacity [Ah] (a tiny one drains in seconds: a low-battery fault)", 0.0001, 100.0),
    ParamSpec("radio_packets_per_s", 1200.0, "ACKed 32-byte nRF24 exchanges per second per gateway", 10.0, 5000.0),
    ParamSpec("radio_latency_ms", 1.0, "extra latency gateway radio -> serial [ms]", 0.0, 100.0),
    ParamSpec("telemetry_period_ms", 20, "poll period until the PC sets one [ms]", 1, 1000),
    ParamSpec("reset_delay_s", 0.3, "bootloader delay between port open (DTR reset) and HELLO [s]", 0.0, 5.0),
    ParamSpec("capture_tol_mm", 6.0, "connector capture tolerance: edge midpoints within [mm]", 0.1, 50.0),
    ParamSpec("capture_tol_deg", 4.0, "connector capture tolerance: antiparallel within [deg]", 0.1, 30.0),
    ParamSpec("camera_noise_mm", 1.0, "σ of the ground-truth 'camera' position noise [mm]", 0.0, 100.0),
    ParamSpec("ground_truth_rate_hz", 10.0, "ground truth publish rate [Hz]", 0.1, 100.0),
    ParamSpec("loss_rate", 0.0, "radio packet loss probability per packet and direction", 0.0, 1.0, True),
    ParamSpec("corrupt_rate", 0.0, "per-byte corruption probability gateway -> PC", 0.0, 1.0, True),
    ParamSpec("rx_corrupt_rate", 0.0, "per-byte corruption probability PC -> gateway", 0.0, 1.0, True),
    ParamSpec("garbage_bytes_per_s", 0.0, "random bytes injected into the gateway -> PC stream [1/s]",
              0.0, 100000.0, True),
    ParamSpec("dropout_modules", [0], "module ids that go silent (0 = none)", dynamic=True),
    ParamSpec("dropout_after_s", 0.0, "dropout_modules go silent this long after start [s] (0 = at once)",
              0.0, 1.0e6, True),
    ParamSpec("unplug_s", 0.0, "set > 0 to unplug every gateway for this long [s] (pty closed, reopened "
                               "under a new name; tcp connection dropped)", 0.0, 600.0, True),
)


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(description=spec.description, read_only=not spec.dynamic)
    if spec.lo is not None and spec.hi is not None:
        if isinstance(spec.default, bool) or not isinstance(spec.default, (int, float)):
            pass
        elif isinstance(spec.default, int):
            d.integer_range = [IntegerRange(from_value=int(spec.lo), to_value=int(spec.hi), step=1)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(spec.lo), to_value=float(spec.hi),
                                                         step=0.0)]
    return d


def declare(node: Node, specs: tuple[ParamSpec, ...]) -> dict[str, Any]:
    """Declare `specs` on `node` (ranges enforced by rclpy) and return their current values."""
    values: dict[str, Any] = {}
    for spec in specs:
        param = node.declare_parameter(spec.name, spec.default, _descriptor(spec))
        values[spec.name] = param.value
    return values
