"""The pre-compiled CDR of JointState / ModuleTelemetry against the middleware's serialiser."""
from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from hypothesis import given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from rhomorph_driver import cdr
from rhomorph_driver import conversions as cv
from rhomorph_driver import protocol as p
from rhomorph_msgs.msg import LinkStats, ModuleTelemetry

finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
# rosidl's field check (ROS_PYTHON_CHECK_FIELDS=1) takes a float32 field's bound as
# +-3.402823466e+38, just below FLT_MAX (3.4028234663852886e+38), which it refuses: the largest
# float32 below that bound is the widest value a message takes.
F32_MAX = 3.4028232635611926e+38
f32 = st.floats(min_value=-F32_MAX, max_value=F32_MAX, width=32)
u32 = st.integers(0, 2 ** 32 - 1)


@settings(max_examples=200, deadline=None)
@given(module=st.integers(0, 65535), sec=st.integers(0, 2 ** 31 - 1), nanosec=st.integers(0, 999_999_999),
       theta=finite)
def test_joint_state_bytes_read_back_as_the_message(module: int, sec: int, nanosec: int, theta: float) -> None:
    packed = cdr.JointStatePacker(f"module_{module}", cv.joint_name(module)).pack(sec, nanosec, theta)
    want = cv.joint_state(module, theta, Time(sec=sec, nanosec=nanosec))
    assert deserialize_message(packed, JointState) == want
    # the same bytes as the middleware's, up to the padding it leaves uninitialised
    assert packed[:4] == serialize_message(want)[:4] == cdr.ENCAPSULATION_CDR_LE


@settings(max_examples=200, deadline=None)
@given(module=st.integers(0, 65535), sec=st.integers(0, 2 ** 31 - 1), nanosec=st.integers(0, 999_999_999),
       seq=u32, theta=finite, raw=st.integers(0, 4095), servo=st.integers(-2 ** 31, 2 ** 31 - 1),
       target=finite, reached=st.booleans(), magnets=st.integers(0, 15), battery_mv=st.integers(0, 65535),
       link=st.tuples(u32, u32, u32, u32, u32, u32, f32), flags=st.integers(0, 65535))
def test_telemetry_bytes_read_back_as_the_message(module: int, sec: int, nanosec: int, seq: int, theta: float,
                                                  raw: int, servo: int, target: float, reached: bool,
                                                  magnets: int, battery_mv: int,
                                                  link: tuple[int, int, int, int, int, int, float],
                                                  flags: int) -> None:
    tel = p.Telemetry(seq, raw, servo, 0, magnets, battery_mv, 0, 0)
    stats = LinkStats(sent=link[0], acked=link[1], retries=link[2], lost=link[3], duplicates=link[4],
                      corrupt=link[5], quality=link[6])
    packed = cdr.TelemetryPacker(f"module_{module}").pack(
        sec, nanosec, module, seq, theta, raw, servo, target, reached, magnets, battery_mv / 1000.0,
        cv.link_tuple(stats), flags)
    want = cv.telemetry_msg(module, tel, theta, seq, target, reached, flags, stats, Time(sec=sec, nanosec=nanosec))
    want = deserialize_message(serialize_message(want), ModuleTelemetry)  # float32 fields rounded alike
    assert deserialize_message(packed, ModuleTelemetry) == want


def test_nan_target_and_quality_survive() -> None:
    """Idle modules publish target_theta NaN; a link without sends has quality NaN."""
    packed = cdr.TelemetryPacker("module_3").pack(1, 2, 3, 4, 1.0, 5, 6, math.nan, False, 0, 12.0,
                                                  (0, 0, 0, 0, 0, 0, math.nan), 0)
    msg = deserialize_message(packed, ModuleTelemetry)
    assert math.isnan(msg.target_theta) and math.isnan(msg.link.quality)
    assert list(msg.magnets) == [ModuleTelemetry.MAGNET_RELEASED] * 4


def test_the_start_up_check_refuses_a_layout_that_disagrees() -> None:
    good_js, good_tel = cdr.JointStatePacker("module_7", cv.joint_name(7)), cdr.TelemetryPacker("module_7")
    assert cv.packers_agree(7, good_js, good_tel)
    assert not cv.packers_agree(7, cdr.JointStatePacker("module_7", "elbow"), good_tel)
    assert not cv.packers_agree(7, good_js, cdr.TelemetryPacker("module_8"))


def test_the_driver_publishes_the_same_messages_as_bytes_and_as_objects() -> None:
    """Over real DDS: a driver's telemetry published as pre-compiled CDR and through the
    message-object fallback arrive as the same JointState / ModuleTelemetry."""
    import dataclasses
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data

    from rhomorph_common.threads import SpinThread
    from rhomorph_driver.driver_node import ModuleDriver
    from rhomorph_driver.link import GatewayLink

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        link = GatewayLink("gw", [])  # never started: on_telemetry is fed by hand
        drv = ModuleDriver(link, 5, [Parameter("module_id", value=5)], context=ctx)
        assert drv._raw  # this middleware agrees with cdr.py
        listener = rclpy.create_node("cdr_listener", context=ctx)
        got: dict[str, list[object]] = {"js": [], "tel": []}
        listener.create_subscription(JointState, "/rhomorph/module_5/joint_states", got["js"].append,
                                     qos_profile_sensor_data)
        listener.create_subscription(ModuleTelemetry, "/rhomorph/module_5/telemetry", got["tel"].append,
                                     qos_profile_sensor_data)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(listener)
        spin = SpinThread(ex).start()
        deadline = time.monotonic() + 10
        while drv._tel_pub.get_subscription_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        tel = p.Telemetry(77, 1024, -4321, -4321, 0b0110, 12150, 0, 0)
        for raw in (True, False):
            drv._raw = raw
            n = len(got["tel"])
            drv.on_telemetry(tel, time.monotonic())
            deadline = time.monotonic() + 5
            while (len(got["tel"]) <= n or len(got["js"]) <= n) and time.monotonic() < deadline:
                time.sleep(0.01)
            tel = dataclasses.replace(tel, sequence=tel.sequence + 1)
        spin.stop()
        assert len(got["tel"]) == 2 and len(got["js"]) == 2, got
        as_bytes, as_objects = got["tel"]
        assert as_bytes.sequence == 77 and as_objects.sequence == 78
        as_objects.sequence = 77
        as_bytes.header.stamp = as_objects.header.stamp  # published a moment apart
        for m in (as_bytes, as_objects):  # idle and nothing sent yet: NaN (which != NaN)
            assert math.isnan(m.target_theta) and math.isnan(m.link.quality)
            m.target_theta, m.link.quality = 0.0, 0.0
        assert as_bytes == as_objects
        assert list(as_bytes.magnets) == [0, 1, 1, 0] and as_bytes.servo_position == -4321
        js_bytes, js_objects = got["js"]
        js_bytes.header.stamp = js_objects.header.stamp
        assert js_bytes == js_objects and js_bytes.name == [cv.joint_name(5)]
        drv.destroy_node()
        listener.destroy_node()
    finally:
        ctx.try_shutdown()


def test_wire_flags_map_to_their_telemetry_faults_one_by_one() -> None:
    from rhomorph_msgs.msg import ModuleTelemetry

    pairs = {p.FLAG_ENCODER: ModuleTelemetry.FAULT_ENCODER, p.FLAG_SERVO_STALL: ModuleTelemetry.FAULT_SERVO_STALL,
             p.FLAG_LOW_BATTERY: ModuleTelemetry.FAULT_LOW_BATTERY, p.FLAG_BROWNOUT: ModuleTelemetry.FAULT_BROWNOUT,
             p.FLAG_RADIO: ModuleTelemetry.FAULT_RADIO}
    for flag, fault in pairs.items():
        assert cv.fault_flags(flag) == fault
    assert cv.fault_flags(p.FLAG_ENCODER | p.FLAG_BROWNOUT) == ModuleTelemetry.FAULT_ENCODER | ModuleTelemetry.FAULT_BROWNOUT
    assert cv.fault_flags(0) == ModuleTelemetry.FAULT_NONE
    assert cv.fault_flags(0x80) == 0  # a bit the protocol does not define is not a fault
