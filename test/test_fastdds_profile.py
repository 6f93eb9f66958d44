"""scripts/env.sh turns Fast DDS's intra-process delivery off (see the profile for why).

The profile must be the one in use (env.sh points FASTRTPS_DEFAULT_PROFILES_FILE at it unless
the user set a profile), and Fast DDS must accept it: a file it cannot parse is reported with
"XMLPARSER Error" and then ignored without any other sign, so the check runs a real node
process with it, beside a control with a broken copy.
"""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from ros_testing import WORKSPACE

PROFILE = WORKSPACE / "src" / "rhomorph_bringup" / "config" / "fastdds_no_intraprocess.xml"

# Two participants in one process (two contexts), as in the test process and the tools.
PUBSUB = '''
import os, threading, time
import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import String

def node(name):
    ctx = Context()
    rclpy.init(context=ctx, signal_handler_options=SignalHandlerOptions.NO)
    n = rclpy.create_node(name, context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(n)
    threading.Thread(target=ex.spin, daemon=True).start()
    return n

got = []
a, b = node("profile_pub"), node("profile_sub")
pub = a.create_publisher(String, "profile_check", 10)
b.create_subscription(String, "profile_check", got.append, 10)
t0 = time.monotonic()
while not got and time.monotonic() - t0 < 30.0:
    pub.publish(String(data="x"))
    time.sleep(0.1)
print("received", bool(got), flush=True)
os._exit(0)
'''


def _env_sh(preset: dict[str, str]) -> str:
    env = {"PATH": "/usr/bin:/bin", "HOME": "/tmp", **preset}
    out = subprocess.run(["bash", "-c", f'. "{WORKSPACE / "scripts" / "env.sh"}" >/dev/null 2>&1; '
                                        'printf "[%s]" "${FASTRTPS_DEFAULT_PROFILES_FILE-unset}"'],
                         env=env, capture_output=True, text=True, timeout=60, check=True)
    return out.stdout


def test_env_sh_points_fast_dds_at_the_profile_unless_one_is_set() -> None:
    assert _env_sh({}) == f"[{PROFILE}]"
    assert _env_sh({"FASTRTPS_DEFAULT_PROFILES_FILE": "/lab/mine.xml"}) == "[/lab/mine.xml]"
    assert _env_sh({"FASTDDS_DEFAULT_PROFILES_FILE": "/lab/mine.xml"}) == "[unset]"


def _run_with(profile: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    return subprocess.run([sys.executable, "-c", PUBSUB], env=env, capture_output=True,
                          text=True, timeout=90)


def test_fast_dds_accepts_the_profile_and_two_participants_in_a_process_still_talk(
        tmp_path: Path) -> None:
    assert os.environ.get("FASTRTPS_DEFAULT_PROFILES_FILE") == str(PROFILE)  # the suite's own
    ok = _run_with(PROFILE)
    assert "XMLPARSER" not in ok.stdout + ok.stderr, ok.stderr
    assert "received True" in ok.stdout, (ok.stdout, ok.stderr)
    broken = tmp_path / "broken.xml"  # the control: a value Fast DDS does not know
    broken.write_text(PROFILE.read_text().replace(">OFF<", ">OF<"))
    bad = _run_with(broken)
    assert "XMLPARSER" in bad.stdout + bad.stderr, (bad.stdout, bad.stderr)
