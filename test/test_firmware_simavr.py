"""The gateway's AVR binary itself (firmware/build/avr/gateway.elf, the image that is flashed)
in simavr: its UART on a pty, the PC side's real serial code (GatewayLink over pyserial), the
radio a register-level nRF24L01+ stub on the simulated SPI bus (firmware/host/simavr_gateway.c)
that ACKs modules 1 and 2 with telemetry and never answers module 3. This proves the AVR
build — UART at 1 Mbaud with its interrupt rings, Timer0, the nRF24 driver's register
sequence, the EEPROM-less defaults — not only the host build of the core."""
from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

from ros_testing import WORKSPACE, ProcessGroup, wait_for
from rhomorph_driver import protocol as p
from rhomorph_driver.link import GatewayLink, LinkConfig

FIRMWARE = WORKSPACE / "firmware"


def test_avr_gateway_binary_in_simavr_talks_to_the_link(processes: ProcessGroup, tmp_path: Path) -> None:
    r = subprocess.run([str(WORKSPACE / "scripts" / "setup_firmware.sh")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    r = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "avr", "host"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    ports = tmp_path / "ports.json"
    processes.start("simavr", [str(FIRMWARE / "build" / "host" / "simavr_gateway"),
                               str(FIRMWARE / "build" / "avr" / "gateway.elf"), "--modules", "1,2",
                               "--ports-file", str(ports)])
    wait_for(ports.exists, 20.0, what="the simulated AVR's pty")
    link = GatewayLink("gw0", [json.loads(ports.read_text())["gw0"]],
                       LinkConfig(telemetry_period_ms=20, command_timeout_s=1.5))
    tel: dict[int, list[p.Telemetry]] = {1: [], 2: [], 3: []}
    link.add_telemetry_callback(lambda m, t, now: tel[m].append(t))
    link.start()
    try:
        assert link.wait_connected(15.0), link.last_error
        # the gateway's EEPROM is empty: it serves its compiled-in default modules
        assert link.hello is not None and link.hello.firmware_id == "RMGW1.1"
        assert (link.hello.gateway_id, link.hello.session) == ("gw0", 0)  # unconfigured EEPROM: gw0, real: 0
        assert link.hello.modules == (1, 2, 3) and link.hello.window == 3
        wait_for(lambda: link.rate_confirmed, 10.0, what="TELEMETRY_RATE acknowledged")
        wait_for(lambda: len(tel[1]) > 20 and len(tel[2]) > 20, 20.0, what="telemetry of modules 1, 2")
        assert tel[3] == []
        # a command over the simulated SPI to the stub radio and back: ACK, and the stub's
        # telemetry echoes it
        ok, why = link.send_sync(2, p.ServoTarget(-4321, 500), 5.0)
        assert ok, why
        wait_for(lambda: tel[2][-1].servo_target == -4321, 5.0, what="the target in module 2's telemetry")
        seq = tel[2][-1].last_command_seq
        assert seq > 0
        ok, why = link.send_sync(1, p.MagnetCmd((p.MagnetAction.RELEASE,) + (p.MagnetAction.KEEP,) * 3), 5.0)
        assert ok, why
        # module 3 never answers: MAX_RT after 5 retransmissions -> NACK RADIO_LOST, retried by
        # the PC until its deadline
        t0 = time.monotonic()
        ok, why = link.send_sync(3, p.ServoTarget(1, 0), 5.0)
        assert not ok and time.monotonic() - t0 >= 1.0, why
        assert link.stats.nacks >= 1
        # a module the gateway does not serve is refused at once
        ok, why = link.send_sync(9, p.ServoTarget(1, 0), 5.0)
        assert not ok and "UNKNOWN_MODULE" in why
        # corrupt bytes from the PC are dropped and counted by the AVR's decoder
        link._write(b"\x00\x05\x01\x02\x03\x04\x00")
        wait_for(lambda: link.gateway_status is not None and link.gateway_status.serial_rx_dropped >= 1,
                 5.0, what="serial_rx_dropped in GATEWAY_STATUS")
        wait_for(lambda: 3 in link.module_status and link.module_status[3].lost > 6, 5.0,
                 what="module 3's lost exchanges")
        st = link.module_status
        assert st[1].acked > 20 and st[1].lost == 0 and st[1].retries == 0
        assert st[3].acked == 0 and st[3].lost == st[3].sent
        # polls to module 3: 1 retransmission each; its lost commands: 5 each
        assert st[3].retries >= st[3].lost
        # the AVR's clock keeps up with the wall clock within a factor (simavr paces to it)
        up = link.gateway_status.uptime_ms
        assert up > 1000
    finally:
        link.close()
    processes.stop("simavr")
    log = (tmp_path / "simavr.log").read_text()
    assert "RADIO channel 76 module 2 payload 10" in log   # the SERVO_TARGET went out over SPI
    assert "RADIO channel 76 module 3 payload 01" in log   # and polls to the silent module
    assert "stopped (running)" in log                  # not crashed, not stopped
    assert link.stats.gateway_resets == 0              # one HELLO: the watchdog never fired


def test_avr_gateway_reads_its_eeprom_configuration(processes: ProcessGroup, tmp_path: Path) -> None:
    """tools/eeprom_image.py's image in the simulated EEPROM: the gateway serves those modules
    on that RF channel, and announces the gateway id of the image (version 2) in HELLO."""
    import sys

    sys.path.insert(0, str(FIRMWARE / "tools"))
    import eeprom_image

    r = subprocess.run(["make", "-s", "-C", str(FIRMWARE), "avr", "host"], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    ee = eeprom_image.image(80, [7, 4, 300], "lab-gw-A")
    assert ee[:3] == b"RM\x02" and ee[-16:] == b"lab-gw-A".ljust(16, b"\0")
    assert eeprom_image.intel_hex(ee).splitlines()[-1] == ":00000001FF"
    ports = tmp_path / "ports.json"
    processes.start("simavr", [str(FIRMWARE / "build" / "host" / "simavr_gateway"),
                               str(FIRMWARE / "build" / "avr" / "gateway.elf"), "--modules", "300",
                               "--ports-file", str(ports), "--eeprom", ee.hex()])
    wait_for(ports.exists, 20.0, what="the simulated AVR's pty")
    link = GatewayLink("gw0", [json.loads(ports.read_text())["gw0"]], LinkConfig(telemetry_period_ms=50))
    got: list[int] = []
    link.add_telemetry_callback(lambda m, t, now: got.append(m))
    link.start()
    try:
        assert link.wait_connected(15.0), link.last_error
        assert link.hello is not None and link.hello.modules == (7, 4, 300)
        assert (link.hello.gateway_id, link.hello.session) == ("lab-gw-A", 0)
        wait_for(lambda: 300 in got, 10.0, what="telemetry of module 300")
        assert set(got) == {300}
    finally:
        link.close()
    processes.stop("simavr")
    log = (tmp_path / "simavr.log").read_text()
    assert "RADIO channel 80 module 300 payload 01" in log and "channel 76" not in log
