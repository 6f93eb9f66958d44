"""The air between a host-built gateway (gateway_host) and host-built modules.

Each module is the module firmware's core (librmcore.so through ctypes, the same C as on the
Nano) attached to the Python simulator's physics (rhomorph_driver.sim.SimModule: servo, cable
slack, θ, AS5600 counts, battery). The gateway connects over TCP and asks for one exchange at
a time (framing in host/gateway_host.c); the bridge delivers the payload to the module's
firmware, which applies it (or not: its duplicate rule), and answers with the ACK payload the
module had loaded before, then loads its newest telemetry — as an nRF24L01+ does.

    python firmware/host/radio_bridge.py --fleet FLEET.yaml [--port 0]   (prints "RADIO port N")
"""
from __future__ import annotations

import argparse
import math
import random
import socket
import sys
import threading
import time
from collections import defaultdict, deque
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from rhomorph_driver.fake.sim import SimModule

sys.path.insert(0, str(Path(__file__).resolve().parent))
import rmcore  # noqa: E402


def now_ms() -> int:
    return int(time.monotonic() * 1000.0) & 0xFFFFFFFF


class FirmwareModule:
    """Module firmware core + simulated hardware."""

    def __init__(self, sim: SimModule, start_ms: int) -> None:
        self.sim = sim
        self.fw = rmcore.Module(sim.module_id, start_ms)
        self.online = True
        self.encoder_ok = True
        self.coil_fault_ma = 0  # added to the measured coil current (a shorted driver)
        self._sense(start_ms)
        self.loaded = self.fw.telemetry()

    def _sense(self, t: int) -> None:
        s = self.sim
        coils_on = sum(1 for m in s.magnets if not m)
        self.fw.tick(t, raw=s.raw_count(), servo=int(round(s.servo)),
                     battery_mv=max(0, min(0xFFFF, round(s.battery_v * 1000))),
                     encoder_ok=self.encoder_ok, coil_ma=500 * coils_on + self.coil_fault_ma)

    def actuate(self) -> None:
        """Firmware outputs -> the simulated servo driver and coils."""
        s = self.sim
        fw = self.fw
        if fw.servo_valid:
            s.servo_target = float(fw.servo_target)
            s.speed = min(float(fw.servo_speed), s.physics.servo_speed_counts_s)
        coils = fw.coils
        s.magnets = [not (coils >> k) & 1 for k in range(4)]

    def step(self, t: int, dt: float) -> None:
        self.sim.step(dt)
        self._sense(t)
        self.actuate()

    def receive(self, t: int, payload: bytes) -> bytes:
        """A payload arrived: the auto-ACK carries the loaded payload; then the firmware
        applies it and loads its newest telemetry."""
        ack = self.loaded
        self.fw.on_radio(t, payload)
        self.actuate()
        self.loaded = self.fw.telemetry()
        return ack


class RadioBridge:
    """TCP server for one gateway_host; modules stepped every 4 ms in a thread."""

    PHYSICS_DT = 0.004

    def __init__(self, sims: dict[int, SimModule], port: int = 0, loss_rate: float = 0.0, seed: int = 1) -> None:
        t = now_ms()
        self.lock = threading.RLock()
        self.modules = {m: FirmwareModule(s, t) for m, s in sims.items()}
        self.loss_rate = loss_rate
        self.rng = random.Random(seed)
        self.exchanges: dict[int, deque[tuple[float, int, int]]] = defaultdict(lambda: deque(maxlen=20000))
        self.payloads: deque[tuple[float, int, bytes]] = deque(maxlen=20000)
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", port))
        self._srv.listen(1)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=self._serve, name="radio-bridge", daemon=True),
                         threading.Thread(target=self._physics, name="radio-physics", daemon=True)]

    def start(self) -> RadioBridge:
        for th in self._threads:
            th.start()
        return self

    def close(self) -> None:
        self._stop.set()
        try:
            self._srv.close()
        except OSError:
            pass
        for th in self._threads:
            th.join(timeout=2.0)

    def polls_per_s(self, module: int, window_s: float) -> float:
        """Polls (type 0x01) of `module` delivered over the last window_s seconds, per second."""
        t_end = time.monotonic()
        with self.lock:
            n = sum(1 for t, typ, _ in self.exchanges[module] if typ == 0x01 and t >= t_end - window_s)
        return n / window_s

    def _physics(self) -> None:
        last = time.monotonic()
        while not self._stop.is_set():
            time.sleep(self.PHYSICS_DT)
            wall = time.monotonic()
            steps = min(50, int((wall - last) / self.PHYSICS_DT))
            if steps <= 0:
                continue
            last += steps * self.PHYSICS_DT
            if steps == 50:
                last = wall
            with self.lock:
                t = now_ms()
                for _ in range(steps):
                    for m in self.modules.values():
                        m.step(t, self.PHYSICS_DT)

    def _serve(self) -> None:
        self._srv.settimeout(0.2)
        while not self._stop.is_set():
            try:
                cli, _ = self._srv.accept()
            except (TimeoutError, OSError):
                continue
            cli.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            cli.settimeout(0.2)
            with cli:
                buf = b""
                while not self._stop.is_set():
                    try:
                        data = cli.recv(4096)
                    except TimeoutError:
                        continue
                    except OSError:
                        break
                    if not data:
                        break
                    buf += data
                    while buf and len(buf) >= 1 + buf[0]:
                        n = buf[0]
                        msg, buf = buf[1:1 + n], buf[1 + n:]
                        attempts, ack = self.exchange(msg[0] | msg[1] << 8, msg[2], msg[3:])
                        cli.sendall(bytes([1 + len(ack), attempts]) + ack)

    def exchange(self, module: int, arc: int, payload: bytes) -> tuple[int, bytes]:
        """One nRF24 transaction with up to `arc` auto-retransmissions: (attempts, ACK payload)."""
        with self.lock:
            t = now_ms()
            mod = self.modules.get(module)
            self.payloads.append((time.monotonic(), module, payload))
            if mod is None or not mod.online:
                return 0, b""
            for attempt in range(1, arc + 2):
                if self.rng.random() < self.loss_rate:
                    continue  # the payload did not arrive
                ack = mod.receive(t, payload)
                if self.rng.random() < self.loss_rate:
                    continue  # it arrived, its auto-ACK did not come back
                self.exchanges[module].append((time.monotonic(), payload[0], attempt))
                return attempt, ack
            return 0, b""


def sims_from_fleet(fleet: Path, servo_speed: float = 13500.0, seed: int = 0) -> dict[int, SimModule]:
    """Simulated module hardware at the fleet file's initial θ, with its calibrations."""
    import yaml
    from rhomorph_driver.fleet_config import load_driver_config
    from rhomorph_driver.fake.sim import PhysicsParams, build_modules

    doc = yaml.safe_load(fleet.read_text())
    thetas = {int(m["id"]): math.radians(float(m.get("theta_deg", 90.0))) for m in doc["modules"]}
    cfg = load_driver_config(fleet)
    return build_modules(thetas, cfg.calibration, PhysicsParams(servo_speed_counts_s=servo_speed), seed)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--fleet", type=Path, required=True)
    ap.add_argument("--port", type=int, default=0)
    ap.add_argument("--loss-rate", type=float, default=0.0)
    args = ap.parse_args(argv)
    bridge = RadioBridge(sims_from_fleet(args.fleet), args.port, args.loss_rate).start()
    print(f"RADIO port {bridge.port}", flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    bridge.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
