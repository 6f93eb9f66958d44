"""`publish_telemetry`: a load generator: ModuleTelemetry for N modules at R Hz, counted.

    publish_telemetry --modules 32 --rate 50 --duration 5 [--wait-subscribers 1] [--timeout 20]

Publishes on /rhomorph/module_<i>/telemetry (reliable, depth 10, volatile: the fleet's
sensor QoS) after each topic has `--wait-subscribers` matched subscriptions, then prints
one JSON line {"published": {topic: count}, ...} and exits. Used by tests and the bench.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence


def build_parser() -> argparse.ArgumentParser:
    """Options of the load generator."""
    p = argparse.ArgumentParser(prog="publish_telemetry", description=__doc__.split("\n")[0])
    p.add_argument("--modules", type=int, default=32, help="module ids 1..N (1..512)")
    p.add_argument("--rate", type=float, default=50.0, help="messages per second per module (0.1..1000)")
    p.add_argument("--duration", type=float, default=5.0, help="seconds of publishing (> 0)")
    p.add_argument("--wait-subscribers", type=int, default=1, help="matched subscriptions per topic to wait for")
    p.add_argument("--wait-modules", default="", help="comma-separated module ids whose topics must be matched "
                   "(default: all)")
    p.add_argument("--timeout", type=float, default=30.0, help="deadline for the subscribers to appear [s]")
    p.add_argument("--linger", type=float, default=1.0, help="seconds to keep the publishers after the last message")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Publish, then print the counts as JSON."""
    args = build_parser().parse_args(argv)
    if not (1 <= args.modules <= 512 and 0.1 <= args.rate <= 1000 and args.duration > 0):
        print("publish_telemetry: --modules 1..512, --rate 0.1..1000, --duration > 0", file=sys.stderr)
        return 2
    import rclpy
    from rhomorph_common.qos import SENSOR_QOS

    from rhomorph_msgs.msg import ModuleTelemetry

    rclpy.init()
    node = rclpy.create_node("rhomorph_telemetry_load")
    try:
        qos = SENSOR_QOS
        ids = list(range(1, args.modules + 1))
        pubs = {i: node.create_publisher(ModuleTelemetry, f"/rhomorph/module_{i}/telemetry", qos) for i in ids}
        waited = {i: pubs[i] for i in (map(int, args.wait_modules.split(",")) if args.wait_modules else ids)}
        deadline = time.monotonic() + args.timeout
        while any(p.get_subscription_count() < args.wait_subscribers for p in waited.values()):
            if time.monotonic() > deadline:
                missing = [i for i, p in waited.items() if p.get_subscription_count() < args.wait_subscribers]
                print(json.dumps({"error": f"no subscriber within {args.timeout} s", "modules": missing}))
                return 1
            time.sleep(0.05)
        counts = {i: 0 for i in ids}
        period = 1.0 / args.rate
        msg = ModuleTelemetry()
        msg.magnets = [1, 1, 1, 1]
        msg.battery_voltage = 12.0
        t0 = time.monotonic()
        late = 0
        n_ticks = int(round(args.duration * args.rate))
        for k in range(n_ticks):
            target = t0 + k * period
            now = time.monotonic()
            if target > now:
                time.sleep(target - now)
            elif now - target > period:
                late += 1
            stamp = node.get_clock().now().to_msg()
            for i in ids:
                msg.header.stamp = stamp
                msg.header.frame_id = f"module_{i}"
                msg.module_id = i
                msg.sequence = k
                msg.theta = 1.5707963267948966
                pubs[i].publish(msg)
                counts[i] += 1
        elapsed = time.monotonic() - t0
        time.sleep(args.linger)
        print(json.dumps({
            "published": {f"/rhomorph/module_{i}/telemetry": n for i, n in counts.items()},
            "total": sum(counts.values()), "elapsed_s": round(elapsed, 3), "late_ticks": late,
            "achieved_rate_hz": round(sum(counts.values()) / elapsed, 1)}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
