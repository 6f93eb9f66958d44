"""Runs simulated gateways behind real ptys or TCP sockets in a thread (pure, no rclpy).

SimRunner owns the endpoints (one per gateway), the SimGateways, the SimModules and the
World, and steps them against the wall clock: physics every 4 ms, geometry every 50 ms,
radio slots and serial bytes every loop. A loop runs at once when the PC sends, when a gateway
has something due that the PC waits for (a queued command's radio slot, an ACK/NACK/HELLO:
SimGateway.next_due), and otherwise at most LOOP_S after the last (telemetry goes out in
those batches). Used by the fake_hardware node, the link tests and the benchmarks
(bench/bench_sim.py: its cost and the command -> ACK round trip).
"""
from __future__ import annotations

import math
import os
import select
import socket
import threading
import time
import tty
from collections.abc import Callable

from ..errors import SimulationError
from ..fleet_config import remove_ports_file, write_ports_file
from .sim import SimGateway, SimModule
from .world import World


class PtyEndpoint:
    """A pseudo-terminal: the gateway side holds the master; the PC opens the slave path like a USB port."""

    def __init__(self) -> None:
        self.fd = -1
        self.url = ""
        self.plugged = False
        self.dropped_tx = 0
        self.plug()

    def plug(self) -> None:
        """Create a new pty (possibly under a new name)."""
        master, slave = os.openpty()
        tty.setraw(slave)
        self.url = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(master, False)
        self.fd = master
        self._hup = select.poll()  # one poll object per pty: peer_open runs every loop
        self._hup.register(master, select.POLLHUP)
        self.plugged = True

    def unplug(self) -> None:
        """Close the master: the PC side sees the device vanish."""
        if self.fd >= 0:
            self._hup.unregister(self.fd)
            os.close(self.fd)
        self.fd = -1
        self.plugged = False

    def peer_open(self) -> bool:
        """True while the PC has the slave open (no POLLHUP on the master)."""
        if self.fd < 0:
            return False
        return not any(ev & select.POLLHUP for _, ev in self._hup.poll(0))

    def read(self) -> bytes:
        """Bytes from the PC (empty if none)."""
        try:
            return os.read(self.fd, 4096)
        except (BlockingIOError, OSError):
            return b""

    def write(self, data: bytes) -> None:
        """Bytes to the PC; what does not fit the pty buffer is dropped (counted)."""
        try:
            n = os.write(self.fd, data)
            self.dropped_tx += len(data) - n
        except (BlockingIOError, OSError):
            self.dropped_tx += len(data)

    def fileno(self) -> int:
        """For select()."""
        return self.fd


class TcpEndpoint:
    """A TCP server standing in for a USB port: one client at a time; a connection is an 'open'."""

    def __init__(self, port: int) -> None:
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._srv.bind(("127.0.0.1", port))
        self._srv.listen(1)
        self._srv.setblocking(False)
        self.url = f"socket://127.0.0.1:{self._srv.getsockname()[1]}"
        self._cli: socket.socket | None = None
        self.plugged = True
        self.dropped_tx = 0

    def plug(self) -> None:
        """Accept connections again."""
        self.plugged = True

    def unplug(self) -> None:
        """Drop the client; refuse new ones until plug()."""
        self._drop()
        self.plugged = False

    def _drop(self) -> None:
        if self._cli is not None:
            self._cli.close()
        self._cli = None

    def peer_open(self) -> bool:
        """Accept a pending client if plugged; True while one is connected."""
        try:
            cli, _ = self._srv.accept()
            if self.plugged and self._cli is None:
                cli.setblocking(False)
                cli.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self._cli = cli
            else:
                cli.close()
        except BlockingIOError:
            pass
        return self._cli is not None

    def read(self) -> bytes:
        """Bytes from the client; a closed connection counts as the port being closed."""
        if self._cli is None:
            return b""
        try:
            data = self._cli.recv(4096)
        except BlockingIOError:
            return b""
        except OSError:
            data = b""
        if not data:
            self._drop()
        return data

    def write(self, data: bytes) -> None:
        """Bytes to the client (dropped if it cannot take them)."""
        if self._cli is None:
            return
        try:
            self._cli.sendall(data)
        except (BlockingIOError, OSError):
            self.dropped_tx += len(data)

    def fileno(self) -> int:
        """For select()."""
        return self._cli.fileno() if self._cli is not None else self._srv.fileno()

    def close(self) -> None:
        """Close everything."""
        self._drop()
        self._srv.close()


class SimRunner:
    """The simulation loop over endpoints; `lock` guards modules/world/gateways for readers."""

    PHYSICS_DT = 0.004
    LOOP_S = 0.002  # longest wait between loops (telemetry batches); replies wake it when due
    WORLD_DT = 0.05  # latching / release checks (and at once after a magnet switched)
    RESIDUAL_LOG_MM = 5.0  # a latched loop's residual past this is logged (each new mm of it)
    WAKE_SLACK_S = 2e-5  # past a due time: select's timeout is rounded, an early wake-up is a wasted loop

    def __init__(self, modules: dict[int, SimModule], gateways: dict[str, SimGateway], world: World | None,
                 transport: str = "pty", tcp_port: int = 0, ports_file: str = "",
                 on_event: Callable[[str], None] | None = None,
                 on_latch_change: Callable[[], None] | None = None) -> None:
        self.modules = modules
        self.gateways = gateways
        self.world = world
        self.ports_file = ports_file
        self.lock = threading.RLock()
        self.endpoints: dict[str, PtyEndpoint | TcpEndpoint] = {}
        self.dropout: set[int] = set()
        self.dropout_after_s = 0.0
        self._on_event = on_event or (lambda s: None)
        self._on_latch_change = on_latch_change or (lambda: None)  # called in the sim thread
        self._unplug_until = 0.0
        self._residual_logged = 0.0
        self._stop = threading.Event()
        self.t0 = time.monotonic()
        for k, name in enumerate(gateways):
            if transport == "pty":
                self.endpoints[name] = PtyEndpoint()
            elif transport == "tcp":
                self.endpoints[name] = TcpEndpoint(tcp_port + k if tcp_port else 0)
            else:
                raise SimulationError(f"transport must be pty or tcp, got {transport!r}")
        self.write_ports()
        self._thread = threading.Thread(target=self._run, name="sim-runner", daemon=True)

    def ports(self) -> dict[str, str]:
        """Gateway name -> URL the PC opens, for the gateways plugged in now (an unplugged USB
        gateway has no device node: udev removes /dev/ttyUSB0)."""
        return {name: ep.url for name, ep in self.endpoints.items() if ep.plugged}

    def write_ports(self) -> None:
        """Write the ports file (if configured) and report the URLs."""
        for name, url in self.ports().items():
            self._on_event(f"gateway {name}: {url}")
        if self.ports_file:
            write_ports_file(self.ports_file, self.ports())

    def start(self) -> None:
        """Start the simulation thread."""
        self._thread.start()

    def unplug(self, seconds: float) -> None:
        """Pull every gateway's USB cable for `seconds` (pty closed, later a new pty; TCP client dropped)."""
        with self.lock:
            self._unplug_until = time.monotonic() + seconds
            for name, ep in self.endpoints.items():
                ep.unplug()
                self.gateways[name].close()
            # the ports file no longer names the closed pty: its number is free at once, and a
            # pty another process opens under it is not this gateway (a fleet reconnecting
            # meanwhile finds no port and retries until plug() writes the new one)
            self.write_ports()

    def now(self) -> float:
        """Simulation time [s] since start."""
        return time.monotonic() - self.t0

    def wait_s(self) -> float:
        """How long the loop may sleep if no bytes arrive [s]: until a gateway has a reply or a
        command slot due (SimGateway.next_due), at most LOOP_S. A wait of a fixed period delayed
        every ACK by up to that period (bench_link B's p99 over 2 ms, issue 15)."""
        with self.lock:  # unplug() clears a gateway's queues from another thread
            due = min((gw.next_due() for gw in self.gateways.values()), default=math.inf)
        return min(self.LOOP_S, max(0.0, due - self.now()) + self.WAKE_SLACK_S)

    def _run(self) -> None:
        last_phys = time.monotonic()
        last_world = last_phys
        while not self._stop.is_set():
            # wait on the open ports only: a pty nobody has open reads as ready (POLLHUP), and
            # waiting on it would spin; whether it opened is checked every loop (peer_open)
            fds = [ep.fileno() for name, ep in self.endpoints.items()
                   if ep.plugged and ep.fileno() >= 0 and (self.gateways[name].is_open or isinstance(ep, TcpEndpoint))]
            wait = self.wait_s()
            readable: set[int] = set()
            try:
                readable = set(select.select(fds, [], [], wait)[0])
            except (OSError, ValueError):
                time.sleep(wait)
            wall = time.monotonic()
            now = wall - self.t0
            with self.lock:
                if self._unplug_until and wall >= self._unplug_until:
                    self._unplug_until = 0.0
                    for ep in self.endpoints.values():
                        ep.plug()
                    self.write_ports()
                for m, mod in self.modules.items():
                    silent = m in self.dropout and now >= self.dropout_after_s
                    if mod.online == silent:
                        mod.online = not silent
                        self._on_event(f"module {m} {'dropped out (silent)' if silent else 'back online'}")
                for name, ep in self.endpoints.items():
                    gw = self.gateways[name]
                    is_open = ep.plugged and ep.peer_open()
                    if is_open and not gw.is_open:
                        gw.open(now)
                    elif not is_open and gw.is_open:
                        gw.close()
                    if gw.is_open and ep.fileno() in readable:
                        data = ep.read()
                        if data:
                            gw.receive(data, now)
                steps = 0
                while wall - last_phys >= self.PHYSICS_DT and steps < 50:
                    last_phys += self.PHYSICS_DT
                    steps += 1
                    for mod in self.modules.values():
                        mod.step(self.PHYSICS_DT)
                if steps == 50:
                    last_phys = wall  # fell behind (machine busy): do not try to catch up forever
                switched = [mod for mod in self.modules.values() if mod.magnets_changed]
                for mod in switched:
                    mod.magnets_changed = False
                # periodically, and at once when a magnet switched: a release is not held up
                # by the next periodic step (the planner morphs back as soon as it is reported)
                if self.world is not None and (switched or wall - last_world >= self.WORLD_DT):
                    last_world = wall
                    events = self.world.step(now, {m: mod.theta for m, mod in self.modules.items()},
                                             {m: mod.magnets for m, mod in self.modules.items()})
                    for e in events:
                        self._on_event(f"{e.kind} {e.connection} {e.detail}")
                    peak = self.world.max_loop_residual_mm
                    if peak >= max(self.RESIDUAL_LOG_MM, self._residual_logged + 1.0):
                        self._residual_logged = peak  # how close a morph came to tearing a loop
                        self._on_event(f"largest loop residual so far {peak:.1f} mm")
                    if any(e.kind != "refused" for e in events):
                        self._on_latch_change()
                for name, ep in self.endpoints.items():
                    gw = self.gateways[name]
                    gw.advance(now)
                    out = gw.transmit(now)
                    if out and gw.is_open:
                        ep.write(out)

    def close(self) -> None:
        """Stop the thread, remove the ports file we wrote (a stale path there could later name
        another session's pty), close every endpoint."""
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        if self.ports_file:
            remove_ports_file(self.ports_file, self.ports())
        for ep in self.endpoints.values():
            ep.unplug()
            if isinstance(ep, TcpEndpoint):
                ep.close()

