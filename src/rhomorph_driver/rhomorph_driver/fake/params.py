"""Every ROS parameter of the fake_hardware executable (Table II defaults)."""
from __future__ import annotations

from rhomorph_common.params import ParamSpec

from .sim import FAILSAFE_S

# fake_hardware parameters (Table II defaults); dynamic ones can be changed at run time (fault injection).
SIM_PARAMS = (
    ParamSpec("fleet_file", "", "fleet YAML: modules, connections, root, gateways, calibration"),
    ParamSpec("ports_file", "", "write JSON gateway name -> port URL here (pty slave path or socket://...)"),
    ParamSpec("session", 0, "session token every simulated gateway announces in its HELLO (the launch gives "
              "the drivers the same random one; 0 = none, as on a real gateway)", 0, 0xFFFFFFFF),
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
    ParamSpec("failsafe_s", FAILSAFE_S, "radio silence [s] after which a module holds θ and lets every magnet hold, "
              "as the firmware does (RM_MOD_FAILSAFE_MS, docs/protocol.md §6); 0 = off: a module that hears "
              "nothing keeps driving to its last target", 0.0, 60.0),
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
