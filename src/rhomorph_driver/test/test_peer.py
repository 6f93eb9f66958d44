"""Issue 14.2: a link talks only to the gateway it was given (the HELLO identity block).

Pure checks (codec, refusal rules, fleet file, port resolution), then GatewayLink against
simulated gateways over real ptys: the wrong gateway is refused and receives no command.
"""
from __future__ import annotations

import logging
import random
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import pytest

from rhomorph_driver import protocol as p
from rhomorph_driver.errors import FleetConfigError, ProtocolError
from rhomorph_driver.fake.sim import PhysicsParams, RadioParams, SimGateway, build_modules
from rhomorph_driver.fake.sim_runner import SimRunner
from rhomorph_driver.fleet_config import (GatewayConfig, parse_driver_config, read_ports_file,
                                          write_ports_file)
from rhomorph_driver.link import GatewayLink, LinkConfig
from rhomorph_driver.peer import PeerExpectation, new_session, refusal
from rhomorph_driver.ports import peer_expectation, port_candidates
from ros_testing import wait_for

HELLO = p.Hello(1, p.HelloReason.RESET, "RMGW1.1", 1200, 3, (1, 2, 3), "gw0", 0x12345678)
EXPECT = PeerExpectation("gw0", 0x12345678, (1, 2, 3))


# ------------------------------------------------------------ codec
def test_hello_identity_block_round_trips_and_the_old_layout_still_decodes() -> None:
    for hello in (HELLO, p.Hello(1, p.HelloReason.PING, "SIMGW1.0", 1200, 3, (5,))):
        assert p.Decoder().feed(p.encode_frame(7, 0, hello)) == [p.Frame(p.MsgType.HELLO, 7, 0, hello)]
    payload = p.encode_body(HELLO)
    assert len(payload) == 14 + 2 * 3 + 20
    assert payload[-20:] == b"gw0".ljust(16, b"\0") + (0x12345678).to_bytes(4, "little")
    # any other length is not a HELLO (dropped as every bad frame is)
    assert p.decode_body(p.MsgType.HELLO, 0, payload[:-1]) is None
    assert p.decode_body(p.MsgType.HELLO, 0, payload + b"\0") is None
    with pytest.raises(ProtocolError, match="gateway_id"):
        p.encode_body(p.Hello(1, p.HelloReason.RESET, "x", 1, 1, (1,), "a" * 17))


def test_docs_vector_of_the_hello_with_identity() -> None:
    """docs/protocol.md §9, the HELLO with gateway_id "gw0" and session 0x12345678."""
    wire = bytes.fromhex("04 01 02 28 01 01 01 02 01 08 52 4D 47 57 31 2E 31 06 B0 04 03 03 01 02 02 02 03 "
                         "04 67 77 30 01 01 01 01 01 01 01 01 01 01 01 01 07 78 56 34 12 2D FE 00")
    assert p.encode_frame(0, 0, HELLO) == wire
    text = (Path(__file__).resolve().parents[3] / "docs" / "protocol.md").read_text()
    assert " ".join(f"{b:02X}" for b in wire) in text


# ------------------------------------------------------------ the rule
@pytest.mark.parametrize("hello, why", [
    (HELLO, ""),
    (HELLO.__class__(**{**HELLO.__dict__, "session": 0x12345679}), "session 0x12345679"),
    (HELLO.__class__(**{**HELLO.__dict__, "gateway_id": "gw1"}), "gateway id 'gw1'"),
    (HELLO.__class__(**{**HELLO.__dict__, "modules": (1, 2)}), r"does not serve modules \[3\]"),
    (HELLO.__class__(**{**HELLO.__dict__, "gateway_id": None, "session": 0}), "no identity block"),
])
def test_refusal_names_what_was_found_and_what_was_expected(hello: p.Hello, why: str) -> None:
    got = refusal(hello, EXPECT)
    if not why:
        assert got == ""
    else:
        import re
        assert re.search(why, got), got
        if "identity" not in why and "serve" not in why:
            assert "expected gateway id 'gw0', session 0x12345678" in got


def test_a_legacy_gateway_is_accepted_only_when_the_fleet_file_says_so() -> None:
    old = p.Hello(1, p.HelloReason.RESET, "RMGW1.0", 1200, 3, (1, 2, 3))
    assert "legacy_hello: true" in refusal(old, EXPECT)
    assert refusal(old, PeerExpectation("gw0", 0, (1, 2, 3), legacy_hello=True)) == ""
    assert "does not serve" in refusal(old, PeerExpectation("gw0", 0, (4,), legacy_hello=True))


def test_sessions_are_random_and_never_zero() -> None:
    s = {new_session() for _ in range(200)}
    assert len(s) == 200 and 0 not in s and all(0 < x <= 0xFFFFFFFF for x in s)


# ------------------------------------------------------------ fleet file and ports
def _fleet(**gw: object) -> dict[str, object]:
    return {"modules": [{"id": 1}, {"id": 2}],
            "gateways": [{"name": "gw0", "port": "/dev/ttyUSB0", "modules": [1, 2], **gw}]}


def test_the_fleet_file_names_the_gateway_id_and_checks_it() -> None:
    assert parse_driver_config(_fleet()).gateways[0].expected_id == "gw0"
    cfg = parse_driver_config(_fleet(id="lab-gw-A", legacy_hello=True)).gateways[0]
    assert cfg.expected_id == "lab-gw-A" and cfg.legacy_hello
    assert peer_expectation(cfg, 0) == PeerExpectation("lab-gw-A", 0, (1, 2), True)
    for bad, match in [({"id": "x" * 17}, "cannot be a gateway id"), ({"id": "é"}, "cannot be a gateway id"),
                       ({"id": 7}, "must be a string"), ({"legacy_hello": "yes"}, "true or false"),
                       ({"name": "a-gateway-name-too-long"}, "set `id:`"), ({"serial": 3}, "unknown keys")]:
        with pytest.raises(FleetConfigError, match=match):
            parse_driver_config(_fleet(**bad))


def test_with_a_ports_file_the_fleet_files_device_is_never_a_candidate(tmp_path: Path) -> None:
    """The fake fleet used to fall back to the fleet file's /dev/ttyUSB0 while the ports file
    did not list its gateway: a device it was not given."""
    gw = GatewayConfig("gw0", "/dev/ttyUSB0", 1000000, (1,))
    ports = tmp_path / "ports.json"
    resolve = port_candidates(gw, str(ports), "")
    assert resolve() == []
    write_ports_file(ports, {"gw1": "/dev/pts/5"})
    assert resolve() == []
    write_ports_file(ports, {"gw0": "/dev/pts/7"})
    assert resolve() == ["/dev/pts/7"]
    assert port_candidates(gw, "", "")() == ["/dev/ttyUSB0"]  # a real fleet: the fleet file's


# ------------------------------------------------------------ over real ptys
def _runner(gateway_id: str = "gw0", session: int = 0, ports_file: str = "", legacy: bool = False) -> SimRunner:
    mods = build_modules({i: 1.5707963 for i in (1, 2, 3)}, {}, PhysicsParams(), seed=4)
    gw = SimGateway("gw0", mods, RadioParams(reset_delay_s=0.05), random.Random(3),
                    gateway_id=gateway_id, session=session)
    gw.legacy_hello = legacy
    r = SimRunner(mods, {"gw0": gw}, None, ports_file=ports_file)
    r.start()
    return r


@pytest.fixture
def runners() -> Iterator[list[SimRunner]]:
    made: list[SimRunner] = []
    yield made
    for r in made:
        r.close()


def _link(urls: Sequence[str] | Callable[[], Sequence[str]], expect: PeerExpectation,
          logger: logging.Logger) -> GatewayLink:
    link = GatewayLink("gw0", urls, LinkConfig(backoff_initial_s=0.05, backoff_max_s=0.2),
                       logger=logger, peer=expect)
    link.start()
    return link


def test_another_sessions_gateway_is_refused_and_never_commanded(runners: list[SimRunner],
                                                                caplog: pytest.LogCaptureFixture) -> None:
    ours, theirs = _runner(session=0x1111), _runner(session=0x2222)
    runners += [ours, theirs]
    log = logging.getLogger("test_peer.wrong")
    link = _link([theirs.ports()["gw0"]], PeerExpectation("gw0", 0x1111, (1, 2, 3)), log)
    try:
        with caplog.at_level(logging.INFO, logger="test_peer.wrong"):
            wait_for(lambda: link.peers_refused >= 3, 10.0, what="three refusals")
            # a command sent meanwhile fails at once: it is not queued for "when connected"
            ok, why = link.send_sync(1, p.ServoTarget(100, 0), 2.0)
        assert not ok and "link down" in why and "peer refused" in why, why
        assert not link.connected.is_set() and link.hello is None
        assert "session 0x00002222, not the expected gateway id 'gw0', session 0x00001111" in link.last_error
        errors = [r for r in caplog.records if r.levelno == logging.ERROR]
        assert len(errors) == 1 and "refusing the peer" in errors[0].getMessage()  # once, not per retry
        gw = theirs.gateways["gw0"]
        assert gw.commands_received == 0 and gw.rate_commands_received == 0
        assert all(m.commands_applied == 0 for m in theirs.modules.values())
    finally:
        link.close()
    # the right one is accepted by the same rule
    good = _link([ours.ports()["gw0"]], PeerExpectation("gw0", 0x1111, (1, 2, 3)), log)
    try:
        assert good.wait_connected(10.0) and good.peers_refused == 0
        ok, why = good.send_sync(1, p.ServoTarget(100, 0), 5.0)
        assert ok, why
    finally:
        good.close()


def test_a_reused_pty_path_in_a_stale_ports_file_reaches_no_one(runners: list[SimRunner], tmp_path: Path) -> None:
    """Our fake hardware goes away; the path its ports file named now belongs to another
    session's gateway (as /dev/pts/N is reused): the link refuses it, commands nothing there,
    and connects again when our gateway is back in the ports file."""
    ports = tmp_path / "ports.json"
    ours = _runner(session=0x1111, ports_file=str(ports))
    runners.append(ours)
    link = _link(port_candidates(GatewayConfig("gw0", "/dev/ttyUSB0", 1000000, (1, 2, 3)), str(ports), ""),
                 PeerExpectation("gw0", 0x1111, (1, 2, 3)), logging.getLogger("test_peer.reuse"))
    try:
        assert link.wait_connected(10.0)
        ours.close()
        runners.remove(ours)
        assert read_ports_file(ports) == {}  # removed at close: no stale path left behind
        theirs = _runner(session=0x2222)
        runners.append(theirs)
        write_ports_file(ports, theirs.ports())  # the stale file, as if its path had been reused
        wait_for(lambda: link.peers_refused >= 2, 10.0, what="the reused path refused")
        assert theirs.gateways["gw0"].commands_received == 0
        assert theirs.gateways["gw0"].rate_commands_received == 0
        back = _runner(session=0x1111, ports_file=str(ports))
        runners.append(back)
        wait_for(link.connected.is_set, 10.0, what="the link back on our own gateway")
        assert link.port == back.ports()["gw0"]
    finally:
        link.close()


def test_a_gateway_without_identity_is_refused_unless_legacy_hello(runners: list[SimRunner]) -> None:
    old = _runner(legacy=True)
    runners.append(old)
    log = logging.getLogger("test_peer.legacy")
    link = _link([old.ports()["gw0"]], PeerExpectation("gw0", 0, (1, 2, 3)), log)
    try:
        wait_for(lambda: link.peers_refused >= 1, 10.0, what="the legacy gateway refused")
        assert "no identity block" in link.last_error
        assert old.gateways["gw0"].rate_commands_received == 0
    finally:
        link.close()
    ok_link = _link([old.ports()["gw0"]], PeerExpectation("gw0", 0, (1, 2, 3), legacy_hello=True), log)
    try:
        assert ok_link.wait_connected(10.0)
    finally:
        ok_link.close()


def test_two_links_never_share_one_port(runners: list[SimRunner]) -> None:
    """The port is opened exclusively: a second link on the same pty cannot open it."""
    r = _runner()
    runners.append(r)
    expect = PeerExpectation("gw0", 0, (1, 2, 3))
    a = _link([r.ports()["gw0"]], expect, logging.getLogger("test_peer.a"))
    try:
        assert a.wait_connected(10.0)
        b = _link([r.ports()["gw0"]], expect, logging.getLogger("test_peer.b"))
        try:
            wait_for(lambda: "cannot open" in b.last_error, 10.0, what="the second open refused")
            assert not b.connected.is_set()
        finally:
            b.close()
        assert a.connected.is_set()
    finally:
        a.close()
