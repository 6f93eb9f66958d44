"""GatewayLink against the simulated gateway over a real pty and over TCP (pyserial's real code path)."""
from __future__ import annotations

import os
import random
import threading
import time
import tty
from collections.abc import Callable, Iterator, Sequence
from dataclasses import replace

import pytest

from rhomorph_driver import protocol as p
from rhomorph_driver.link import GatewayLink, LinkConfig
from rhomorph_driver.fake.sim import PhysicsParams, RadioParams, SimGateway, build_modules
from rhomorph_driver.fake.sim_runner import SimRunner
from ros_testing import wait_for


FAST_RESET = RadioParams(reset_delay_s=0.05)  # the radio of these tests (replace() for a variant)


def _runner(n: int = 3, transport: str = "pty", ports_file: str = "", radio: RadioParams | None = None) -> SimRunner:
    mods = build_modules({i: 1.5707963 for i in range(1, n + 1)}, {}, PhysicsParams(), seed=4)
    gw = SimGateway("gw0", mods, radio or FAST_RESET, random.Random(3))
    return SimRunner(mods, {"gw0": gw}, None, transport=transport, ports_file=ports_file)


@pytest.fixture
def sim() -> Iterator[SimRunner]:
    r = _runner()
    r.start()
    yield r
    r.close()


def _link(urls: Sequence[str] | Callable[[], Sequence[str]], config: LinkConfig | None = None) -> GatewayLink:
    link = GatewayLink("gw0", urls, config)
    link.start()
    return link


def test_handshake_then_telemetry_from_every_module(sim: SimRunner) -> None:
    link = _link([sim.ports()["gw0"]])
    got: dict[int, int] = {}
    link.add_telemetry_callback(lambda m, t, r: got.__setitem__(m, got.get(m, 0) + 1))
    try:
        assert link.wait_connected(5.0)
        assert link.hello is not None and link.hello.modules == (1, 2, 3)
        assert link.hello.firmware_id == "SIMGW1.1"
        wait_for(lambda: all(got.get(m, 0) >= 20 for m in (1, 2, 3)), 5.0, what="telemetry of modules 1..3")
        assert not link.is_stale(2, 0.5)
        wait_for(lambda: 2 in link.module_status, 3.0, what="gateway status")
    finally:
        link.close()


def test_a_burst_of_commands_never_overruns_the_gateway(sim: SimRunner) -> None:
    """90 commands at once: at most `window` in flight, none refused for a full queue, all acked."""
    link = _link([sim.ports()["gw0"]])
    results: list[bool] = []
    lock = threading.Lock()
    peak = [0]
    try:
        assert link.wait_connected(5.0)
        for k in range(90):
            link.send(1 + k % 3, p.MagnetCmd((p.MagnetAction.HOLD,) * 4),
                      lambda outcome, why: (lock.acquire(), results.append(outcome.ok), lock.release()), supersede=False)
            peak[0] = max(peak[0], link.inflight())
        wait_for(lambda: len(results) == 90, 10.0, what="90 outcomes")
        assert all(results)
        assert peak[0] <= link.window <= p.command_window()
        gw = sim.gateways["gw0"]
        assert gw.queue_overflows == 0
        assert sum(m.commands_applied for m in sim.modules.values()) == 90
    finally:
        link.close()


def test_corrupted_serial_frames_are_resent_until_acknowledged() -> None:
    r = _runner(radio=replace(FAST_RESET, rx_corrupt_rate=0.02, corrupt_rate=0.01))
    r.start()
    link = _link([r.ports()["gw0"]], LinkConfig(ack_timeout_s=0.05))
    try:
        assert link.wait_connected(5.0)
        outcomes = [link.send_sync(1, p.ServoTarget(1000 + k, 0), 5.0) for k in range(30)]
        assert all(ok for ok, _ in outcomes), outcomes
        assert link.stats.command_resends > 0  # some frames were damaged and sent again
        assert link.corrupt_frames > 0  # damaged frames towards the PC were dropped and counted
        assert r.modules[1].servo_target == 1029
    finally:
        link.close()
        r.close()


def test_unplug_reconnects_under_a_new_name_and_telemetry_resumes(tmp_path: object) -> None:
    ports = os.path.join(str(tmp_path), "ports.json")
    r = _runner(ports_file=ports)
    r.start()
    from rhomorph_driver.fleet_config import read_ports_file
    link = _link(lambda: [read_ports_file(ports).get("gw0", "")],
                 LinkConfig(backoff_initial_s=0.05, backoff_max_s=0.2))
    try:
        assert link.wait_connected(5.0)
        first = link.port
        r.unplug(1.0)
        wait_for(lambda: not link.connected.is_set(), 3.0, what="the link noticing the unplug")
        hold_m, hold_s = os.openpty()  # takes the freed pty number: the gateway comes back under a new name
        wait_for(lambda: link.is_stale(1, 0.2), 2.0, what="telemetry going stale")
        wait_for(lambda: link.connected.is_set(), 10.0, what="reconnect")
        seen = link.stats.telemetry_rx
        wait_for(lambda: link.stats.telemetry_rx > seen + 30, 5.0, what="telemetry after reconnect")
        assert link.stats.disconnects == 1 and link.stats.connects == 2
        assert link.port == read_ports_file(ports)["gw0"]
        assert link.port != first
        os.close(hold_m)
        os.close(hold_s)
    finally:
        link.close()
        r.close()


def test_no_banner_means_no_connection_within_the_deadline(tmp_path: object) -> None:
    """A pty with nobody behind it: HELLO never comes; the link keeps retrying and says why."""
    master, slave = os.openpty()
    tty.setraw(slave)
    path = os.ttyname(slave)
    link = _link([path], LinkConfig(hello_timeout_s=0.3, ping_after_s=0.1, backoff_initial_s=0.05))
    try:
        time.sleep(1.0)
        assert not link.connected.is_set()
        assert "HELLO" in link.last_error
        assert os.read(master, 4096).count(b"\x00") >= 2  # it PINGed (delimiter + frame)
        ok, why = link.send_sync(1, p.ServoTarget(0, 0), 0.2)
        assert not ok
    finally:
        link.close()
        os.close(master)
        os.close(slave)


def test_tcp_transport_works_too() -> None:
    r = _runner(transport="tcp")
    r.start()
    link = _link([r.ports()["gw0"]])
    try:
        assert r.ports()["gw0"].startswith("socket://127.0.0.1:")
        assert link.wait_connected(5.0)
        assert link.send_sync(2, p.ServoTarget(-500, 0), 3.0) == (True, "acknowledged")
        assert r.modules[2].servo_target == -500
    finally:
        link.close()
        r.close()


def test_gateway_reset_while_connected_reinitialises_the_link(sim: SimRunner) -> None:
    """A brown-out resets the gateway (HELLO again): the link re-sends its setup; telemetry goes on."""
    link = _link([sim.ports()["gw0"]])
    try:
        assert link.wait_connected(5.0)
        wait_for(lambda: link.stats.telemetry_rx > 20, 5.0, what="telemetry")
        with sim.lock:
            gw = sim.gateways["gw0"]
            gw.open(sim.now())  # what a reset looks like from the PC: silence, then HELLO
            gw._period = {m: 0.0 for m in gw._period}  # and the poll rates are gone until the PC sets them
        wait_for(lambda: link.stats.gateway_resets == 1, 5.0, what="the link noticing the reset")
        n = link.stats.telemetry_rx
        wait_for(lambda: link.stats.telemetry_rx > n + 20, 5.0, what="telemetry after the re-init")
        assert link.stats.disconnects == 0
    finally:
        link.close()


def test_the_telemetry_rate_is_a_command_retried_until_acknowledged() -> None:
    """TELEMETRY_RATE follows the retry rule: on a lossy PC -> gateway line it is resent until
    the gateway acks it, and the gateway then polls at the PC's period, not its own default."""
    r = _runner(radio=replace(FAST_RESET, rx_corrupt_rate=0.05))  # ~5 % of the bytes the gateway receives are corrupted
    r.start()
    link = _link([r.ports()["gw0"]], LinkConfig(ack_timeout_s=0.05, telemetry_period_ms=55))
    try:
        assert link.wait_connected(5.0)
        wait_for(lambda: link.rate_confirmed, 5.0, what="the gateway's ACK of TELEMETRY_RATE")
        gw = r.gateways["gw0"]
        assert gw.radio.telemetry_period_s != 0.055  # the default differs: the PC's rate was applied
        assert all(abs(gw._period[m] - 0.055) < 1e-9 for m in (1, 2, 3)), gw._period
        assert link.stats.ack_duplicates == 0  # its ACK matched the command in flight
    finally:
        link.close()
        r.close()


def test_a_command_to_a_silent_module_fails_at_its_deadline_and_others_go_through() -> None:
    """Retried until acknowledged *or timed out*: a dropped-out module never acks."""
    r = _runner()
    r.dropout = {2}
    r.start()
    link = _link([r.ports()["gw0"]], LinkConfig(command_timeout_s=0.6))
    try:
        assert link.wait_connected(5.0)
        before = r.modules[2].servo_target
        t0 = time.monotonic()
        ok, why = link.send_sync(2, p.ServoTarget(round(before) + 500, 0), 5.0)
        elapsed = time.monotonic() - t0
        assert not ok and ("RADIO_LOST" in why or "within 0.6 s" in why), why  # retried till then
        assert 0.5 < elapsed < 1.5, elapsed  # at the command's deadline, not at send_sync's
        assert r.modules[2].servo_target == before  # nothing reached the module
        assert link.stats.commands_failed >= 1
        assert link.send_sync(1, p.ServoTarget(100, 0), 5.0) == (True, "acknowledged")
        assert r.modules[1].servo_target == 100
    finally:
        link.close()
        r.close()


def test_reconnect_attempts_back_off_exponentially_up_to_the_limit(tmp_path: object) -> None:
    """No device: the link looks again after 0.1, 0.2, 0.4 ... s, never more than backoff_max_s
    apart, and resolves its candidates anew each time (a device that comes back renamed)."""
    calls: list[float] = []
    pattern = f"{tmp_path}/ttyFAKE*"

    def candidates() -> list[str]:
        calls.append(time.monotonic())
        return [pattern]

    link = _link(candidates, LinkConfig(backoff_initial_s=0.1, backoff_max_s=0.4))
    try:
        wait_for(lambda: len(calls) >= 7, 5.0, what="seven connection attempts")
    finally:
        link.close()
    gaps = [b - a for a, b in zip(calls, calls[1:])][:6]
    for gap, want in zip(gaps, (0.1, 0.2, 0.4, 0.4, 0.4, 0.4)):
        assert want - 0.01 <= gap <= want + 0.09, (gaps, want)
    assert not link.connected.is_set() and link.port == ""


def test_no_command_is_replayed_after_a_link_loss_only_a_hold_waits_for_the_link(tmp_path: object) -> None:
    """docs/protocol.md §5: a command in flight when the link goes away fails ('link lost') and
    is not written again after the reconnect; a target sent while the link is down fails at
    once; a SERVO_HOLD (no target) waits and is delivered after the reconnect."""
    from rhomorph_driver.fleet_config import read_ports_file

    ports = os.path.join(str(tmp_path), "ports.json")
    r = _runner(ports_file=ports)
    r.dropout = {2}  # M2 never acks: its command stays in flight, retried
    r.start()
    link = _link(lambda: [read_ports_file(ports).get("gw0", "")],
                 LinkConfig(backoff_initial_s=0.05, backoff_max_s=0.2))
    outcomes: dict[str, tuple[bool, str]] = {}
    try:
        assert link.wait_connected(5.0)
        before = r.modules[2].servo_target
        link.send(2, p.ServoTarget(round(before) + 800, 0),
                  lambda o, why: outcomes.setdefault("inflight", (o.ok, why)))
        wait_for(lambda: link.inflight() >= 1, 2.0, what="the command in flight")
        r.unplug(0.5)
        wait_for(lambda: "inflight" in outcomes, 3.0, what="the in-flight command failing")
        assert outcomes["inflight"][0] is False and "link lost" in outcomes["inflight"][1]
        assert not link.connected.is_set()
        link.send(1, p.ServoTarget(5000, 0), lambda o, why: outcomes.setdefault("down", (o.ok, why)))
        assert outcomes["down"][0] is False and "link down" in outcomes["down"][1]  # at once
        with r.lock:
            r.modules[1].servo_target = r.modules[1].servo + 3000.0  # M1 moving on its own
        link.send(1, p.ServoHold(), lambda o, why: outcomes.setdefault("hold", (o.ok, why)))
        r.dropout = set()
        wait_for(lambda: "hold" in outcomes, 10.0, what="the hold after the reconnect")
        assert outcomes["hold"] == (True, "acknowledged")
        with r.lock:
            m1 = r.modules[1]
            assert m1.servo_target < m1.servo + 50.0  # stopped where it was, not at +3000
        n = link.stats.telemetry_rx
        wait_for(lambda: link.stats.telemetry_rx > n + 30, 5.0, what="telemetry after the reconnect")
        assert r.modules[2].servo_target == before  # the lost command never reached M2
        assert r.modules[1].servo_target != 5000.0
        assert link.stats.commands_dropped_on_reset >= 1
    finally:
        link.close()
        r.close()


def test_a_connection_failure_is_logged_once_per_reason_not_per_retry(tmp_path: object) -> None:
    """Issue 17.5: the reason at WARNING on the first failure and on each change of reason."""
    import logging

    records: list[logging.LogRecord] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(record)

    log = logging.getLogger("test_link.reasons")
    log.addHandler(Keep())
    log.setLevel(logging.DEBUG)
    missing = f"{tmp_path}/ttyNOPE0"
    cands = [missing]
    attempts: list[float] = []

    def candidates() -> list[str]:
        attempts.append(time.monotonic())
        return list(cands)

    link = GatewayLink("gw0", candidates, LinkConfig(backoff_initial_s=0.02, backoff_max_s=0.05),
                       logger=log)
    link.start()
    try:
        wait_for(lambda: len(attempts) >= 8, 5.0, what="eight attempts on the missing port")
        cands[:] = [f"{tmp_path}/ttyGONE*"]  # the reason changes: a glob that matches nothing
        n = len(attempts)
        wait_for(lambda: len(attempts) >= n + 8, 5.0, what="eight attempts on the glob")
    finally:
        link.close()
    warned = [r.getMessage() for r in records if "cannot connect" in r.getMessage()]
    assert len(warned) == 2, warned
    assert all(r.levelno == logging.WARNING for r in records if "cannot connect" in r.getMessage())
    assert f"cannot open {missing}" in warned[0] and "no port matches" in warned[1], warned
