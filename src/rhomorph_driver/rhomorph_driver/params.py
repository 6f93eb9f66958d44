"""Every ROS parameter of the driver and fleet executables, declared in one place."""
from __future__ import annotations

from rhomorph_common.params import ParamSpec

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
    ParamSpec("connect_timeout_s", 0.0, "fail fast (for scripts): exit with an error naming the "
              "reason if a gateway is not connected within this long [s]; 0 = keep retrying", 0.0, 600.0),
    ParamSpec("session", 0, "session token the gateway's HELLO must carry: 0 for real gateways; the launch "
              "gives its fake hardware and its drivers the same random one (docs/protocol.md §5)", 0, 0xFFFFFFFF),
    ParamSpec("gateway_id", "", "driver only: the id the gateway's HELLO must carry (default: the fleet "
              "file's gateway `id:` or name; required with `port` and no fleet file)"),
    ParamSpec("ports_wait_s", 10.0, "how long to wait at start for ports_file to appear [s]", 0.0, 120.0),
    ParamSpec("autostart", True, "configure and activate at start (lifecycle); false: stay unconfigured "
              "until a manager drives the transitions (ros2 lifecycle set <node> configure)"),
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
