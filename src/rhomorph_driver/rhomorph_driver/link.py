"""GatewayLink: the PC side of one radio gateway over pyserial (pure, no rclpy; thread-safe).

Opens `serial.serial_for_url` (a device, a glob of devices, a pty path or socket://host:port),
waits for the gateway's HELLO banner (sending PING if the open did not reset it), keeps at
most `window` commands unacknowledged so the Nano's 64-byte RX buffer is never outrun,
retries each command until acknowledged or its deadline passes, drops duplicate telemetry,
and reconnects with exponential backoff when the port disappears (re-resolving candidates).

Before any command it proves the peer (issue 14.2, docs/protocol.md §5): the HELLO must carry
the gateway id, session token and modules of the `peer` it was given (rhomorph_driver.peer);
any other gateway is refused (ERROR log, the reason in `last_error` and the diagnostics), the
port is closed and nothing is written to it but the PING that asks for a HELLO. Ports are
opened exclusively (flock): two links never share a device.

Commands are never replayed across a link loss or a gateway reset (docs/protocol.md §5): what
was queued or in flight then fails ("link lost ..."), and a command sent while the link is
down fails at once, because by the time the link is back its target may be stale (a safe
stop that replayed 'holds' from before an outage tore latches). Only the safe commands, which
carry no target, wait for the link: SERVO_HOLD and MAGNET commands that only HOLD.
"""
from __future__ import annotations

import glob
import math
import logging
import threading
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import Enum
from typing import Any, cast

import serial

from . import protocol as p
from .link_stats import LinkStatistics, latency_bin, quantiles
from .peer import PeerExpectation, refusal

def _in_waiting(ser: serial.SerialBase) -> int:
    """Bytes ready to read. Every port serial_for_url opens (device, pty, socket://, loop://) has
    `in_waiting`; pyserial's stubs declare it only on the concrete classes, hence the one cast."""
    return cast("serial.Serial", ser).in_waiting


class CommandOutcome(Enum):
    """How a queued command ended (the reason string beside it is for people)."""

    ACKNOWLEDGED = "acknowledged"
    SUPERSEDED = "superseded"  # dropped unwritten: a newer command of the same kind replaced it
    REFUSED = "refused"        # the gateway answered NACK (not one it retries)
    TIMED_OUT = "timed out"    # no acknowledgement / not delivered before its deadline
    CLOSED = "closed"          # the link closed with the command pending
    LINK_DOWN = "link down"    # not queued while the link is down: it would be stale when back
    NOT_REPLAYED = "not replayed"  # in flight when the link or the gateway reset: never resent

    @property
    def ok(self) -> bool:
        """The module has the command."""
        return self is CommandOutcome.ACKNOWLEDGED


TelemetryCallback = Callable[[int, p.Telemetry, float], None]
DoneCallback = Callable[[CommandOutcome, str], None]


@dataclass
class LinkConfig:
    """Timing of a link [s] and its baud rate."""

    baud: int = 1000000
    read_timeout_s: float = 0.005
    hello_timeout_s: float = 5.0
    ping_after_s: float = 1.0
    ack_timeout_s: float = 0.25
    command_timeout_s: float = 3.0
    backoff_initial_s: float = 0.1
    backoff_max_s: float = 2.0
    telemetry_period_ms: int = 20
    stop_grace_s: float = 0.2      # a loss followed by our own stop within this is the stop


@dataclass
class _Pending:
    seq: int
    module: int
    body: p.Body
    frame: bytes
    deadline: float
    on_done: DoneCallback | None
    t_request: float
    sent_at: float = 0.0
    attempts: int = 0
    kind: str = ""


class GatewayLink:
    """One gateway: background I/O thread, telemetry callbacks, acknowledged command queue."""

    def __init__(self, name: str, candidates: Callable[[], Sequence[str]] | Sequence[str],
                 config: LinkConfig | None = None, logger: Any = None,
                 peer: PeerExpectation | None = None) -> None:
        """`peer`: the gateway this link may talk to (the executables always give one; None, for
        tests of the link itself, accepts any HELLO)."""
        self.name = name
        self.peer = peer
        self.peers_refused = 0  # HELLOs of another gateway than `peer` (connections refused)
        self.config = config or LinkConfig()
        self._candidates = candidates
        self._log = logger or logging.getLogger(f"rhomorph_driver.link.{name}")
        self._lock = threading.RLock()
        self._tx_lock = threading.Lock()
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._write_failed = threading.Event()  # a write failed: the I/O thread reconnects
        self._serial: serial.SerialBase | None = None
        self._decoder = p.Decoder()
        self._corrupt_base = 0
        self._seq = 0
        self._queue: deque[_Pending] = deque()
        self._inflight: dict[int, _Pending] = {}
        self._callbacks: list[TelemetryCallback] = []
        self._dup = p.SequenceFilter(depth=64)
        self._last_rx: dict[int, float] = {}
        self._window = p.command_window()
        self.hello: p.Hello | None = None
        self.rate_confirmed = False  # the gateway acknowledged our TELEMETRY_RATE since its HELLO
        self.port: str = ""
        self.connected = threading.Event()
        self.epoch = 0  # connections so far (+1 at every HELLO): a θ loop started before is stale
        self.stats = LinkStatistics()
        self.module_status: dict[int, p.ModuleStatus] = {}
        self.gateway_status: p.GatewayStatus | None = None
        self.last_error = ""
        self._reported = ""  # the connection failure last logged
        self._last_candidates: list[str] = []
        self._lat_cache: tuple[float, tuple[int, float, float, float]] | None = None
        self._hist_cache: tuple[float, dict[int, int]] | None = None
        self._thread = threading.Thread(target=self._run, name=f"gateway-link-{name}", daemon=True)

    @staticmethod
    def is_safe(body: p.Body) -> bool:
        """A command that cannot move anything to a stale place: SERVO_HOLD, or MAGNET without a
        RELEASE (coil off: the normally-on magnet holds). Only these wait for a lost link."""
        if isinstance(body, p.ServoHold):
            return True
        return isinstance(body, p.MagnetCmd) and p.MagnetAction.RELEASE not in body.actions

    # ------------------------------------------------------------ public API
    def start(self) -> None:
        """Start the I/O thread (it connects, and reconnects, on its own)."""
        self._thread.start()

    def stop_async(self) -> None:
        """Ask the I/O thread to stop, at once (safe on the rclpy context's shutdown, i.e. from
        the SIGINT handler): a peer that goes away from now on is our stop, not a lost link."""
        self._stop.set()
        self._wake.set()

    def close(self, timeout: float = 2.0) -> None:
        """Stop the I/O thread and close the port; pending commands fail."""
        self._stop.set()
        self._wake.set()
        if self._thread.ident is not None:  # started
            self._thread.join(timeout)
        self._close_port()
        with self._lock:
            pend = list(self._inflight.values()) + list(self._queue)
            self._inflight.clear()
            self._queue.clear()
        for c in pend:
            self._finish(c, CommandOutcome.CLOSED, "link closed")

    def add_telemetry_callback(self, cb: TelemetryCallback) -> None:
        """Call `cb(module_id, telemetry, monotonic_rx_time)` from the I/O thread for every new telemetry."""
        with self._lock:
            self._callbacks.append(cb)

    def wait_connected(self, timeout: float) -> bool:
        """Block until the HELLO banner was received (or `timeout` s pass)."""
        return self.connected.wait(timeout)

    def seconds_since_telemetry(self, module: int, now: float | None = None) -> float:
        """Age of the newest telemetry of `module` [s]; inf if none yet."""
        t = self._last_rx.get(module)
        return float("inf") if t is None else (now or time.monotonic()) - t

    def is_stale(self, module: int, timeout_s: float) -> bool:
        """True if `module` sent no telemetry within `timeout_s`."""
        return self.seconds_since_telemetry(module) > timeout_s

    def send(self, module: int, body: p.Body, on_done: DoneCallback | None = None,
             t_request: float | None = None, supersede: bool = True) -> int:
        """Queue a command for `module`; written at once if the window allows. Returns its seq.

        `t_request` (time.monotonic() when the request arrived) makes the link record the
        request -> frame written latency in stats.latencies_s.

        `on_done(outcome, reason)` is called from the I/O thread once acked, refused, superseded or
        timed out. With `supersede`, a not-yet-written command of the same kind for the module is
        dropped (a SERVO_HOLD also drops a SERVO_TARGET not yet written). While the link is down, a
        command that is not `is_safe` fails at once (LINK_DOWN, on_done in the caller's thread).
        """
        with self._lock:
            cmd = self._new_pending(module, body, on_done, t_request)
            seq = cmd.seq
            if not self.connected.is_set() and not self.is_safe(body):
                down = cmd
            else:
                down = None
            kinds = {cmd.kind, "ServoTarget"} if isinstance(body, p.ServoHold) else {cmd.kind}
            superseded = []
            if supersede and down is None:
                superseded = [c for c in self._queue if c.module == module and c.kind in kinds]
                for old in superseded:
                    self._queue.remove(old)
                    # the newer frame carries the older request too: its latency counts from the older one
                    if old.t_request == old.t_request and not old.t_request >= cmd.t_request:
                        cmd.t_request = old.t_request
            if down is None:
                self._queue.append(cmd)
        for old in superseded:  # outcomes outside the lock (see _retransmit)
            self._finish(old, CommandOutcome.SUPERSEDED, "superseded by a newer command")
        if down is not None:
            self._finish(down, CommandOutcome.LINK_DOWN, f"link down ({self.last_error or 'not connected'}): "
                                      "not queued, it would be stale when the link is back")
            return seq
        self._pump()
        return seq

    def send_sync(self, module: int, body: p.Body, timeout: float) -> tuple[bool, str]:
        """Send and wait for the outcome (at most `timeout` s)."""
        done = threading.Event()
        result: list[tuple[bool, str]] = []

        def cb(outcome: CommandOutcome, why: str) -> None:
            result.append((outcome.ok, why))
            done.set()

        self.send(module, body, cb, supersede=False)
        if not done.wait(timeout):
            return False, f"no outcome within {timeout:.1f} s"
        return result[0]

    def latency_summary(self, max_age_s: float = 0.5) -> tuple[int, float, float, float]:
        """(count, median, p99, p99 of the commands written at once) of request -> frame written latencies [s].

        Recomputed at most every max_age_s. "Written at once": the window had room, so the
        caller's thread wrote the frame; the others waited for an acknowledgement first.
        """
        now = time.monotonic()
        cached = self._lat_cache
        if cached is not None and now - cached[0] < max_age_s:
            return cached[1]
        summary = (*quantiles(self.stats.latencies_s), quantiles(self.stats.direct_latencies_s)[2])
        self._lat_cache = (now, summary)
        return summary

    def latency_histogram(self, max_age_s: float = 0.5) -> dict[int, int]:
        """Request -> frame written latencies as {bin: count} (see latency_bin), so links can be pooled.

        Recomputed at most every max_age_s (every module of the link reports the same one).
        """
        now = time.monotonic()
        cached = self._hist_cache
        if cached is not None and now - cached[0] < max_age_s:
            return cached[1]
        hist = dict(Counter(map(latency_bin, list(self.stats.latencies_s))))
        self._hist_cache = (now, hist)
        return hist

    @property
    def window(self) -> int:
        """Commands allowed unacknowledged at once."""
        return self._window

    def inflight(self) -> int:
        """Commands written and not yet acknowledged."""
        with self._lock:
            return len(self._inflight)

    # ------------------------------------------------------------ internals
    def _resolve(self) -> list[str]:
        cands = self._candidates() if callable(self._candidates) else self._candidates
        self._last_candidates = list(cands)
        out: list[str] = []
        for c in cands:
            if any(ch in c for ch in "*?[") and "://" not in c:
                out.extend(sorted(glob.glob(c)))
            elif c:
                out.append(c)
        return out

    def _finish(self, cmd: _Pending, outcome: CommandOutcome, why: str) -> None:
        if outcome.ok:
            self.stats.commands_acked += 1
        else:
            self.stats.commands_failed += 1
        if cmd.on_done is not None:
            try:
                cmd.on_done(outcome, why)
            except Exception:  # a user callback must not kill the link
                self._log.error(f"command callback failed: {traceback.format_exc()}")

    def _write(self, data: bytes) -> None:
        ser = self._serial
        if ser is None:
            raise serial.SerialException("port closed")
        with self._tx_lock:
            ser.write(data)
        self.stats.bytes_tx += len(data)

    def _pump(self) -> None:
        """Write queued commands while the window has room (caller: any thread)."""
        if not self.connected.is_set():
            return
        try:
            while True:
                with self._lock:
                    if not self._queue or len(self._inflight) >= self._window:
                        return
                    cmd = self._queue.popleft()
                    self._inflight[cmd.seq] = cmd
                    cmd.attempts += 1
                    cmd.sent_at = time.monotonic()
                    self.stats.commands_sent += 1
                self._write(b"\x00" + cmd.frame)  # leading delimiter: see docs/protocol.md, framing
                if cmd.attempts == 1 and cmd.t_request == cmd.t_request:  # not NaN: timed request
                    lat = time.monotonic() - cmd.t_request
                    self.stats.latencies_s.append(lat)
                    if threading.current_thread() is self._thread:
                        self.stats.deferred_writes += 1  # waited for a window slot (or a reconnect)
                    else:
                        self.stats.direct_latencies_s.append(lat)
        except (serial.SerialException, OSError) as err:
            self.last_error = f"write failed: {err}"
            self._write_failed.set()  # the I/O thread reconnects
            self._wake.set()

    def _close_port(self) -> None:
        ser = self._serial
        self._serial = None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def _handshake(self, ser: serial.SerialBase) -> p.Hello | None:
        """Wait for HELLO (PING after ping_after_s); None when hello_timeout_s passes."""
        t0 = time.monotonic()
        pinged = False
        dec = p.Decoder()
        while not self._stop.is_set():
            now = time.monotonic()
            if now - t0 > self.config.hello_timeout_s:
                return None
            if not pinged and now - t0 > self.config.ping_after_s:
                with self._tx_lock:
                    ser.write(b"\x00" + p.encode_frame(0, 0, p.Ping()))
                pinged = True
            data = ser.read(max(1, _in_waiting(ser)))
            if not data:
                continue
            self.stats.bytes_rx += len(data)
            for f in dec.feed(data):
                if isinstance(f.body, p.Hello):
                    return f.body
        return None

    def _report_failure(self) -> None:
        """Log why the link cannot connect: at WARNING on the first failure and whenever the
        reason changes, not on every retry (diagnostics say it continuously)."""
        why = self.last_error or "no reason known"
        if why != self._reported:
            self._reported = why
            self._log.warning(f"gateway {self.name}: cannot connect: {why} (retrying with "
                              "backoff; logged again when the reason changes)")

    def _connect(self) -> bool:
        urls = self._resolve()
        if not urls:
            self.last_error = f"no port matches {self._last_candidates}"
        for url in urls:
            try:
                # exclusive: flock on the device, so a port another link holds is never shared
                ser = serial.serial_for_url(url, baudrate=self.config.baud, timeout=self.config.read_timeout_s,
                                            write_timeout=1.0, exclusive=True)
            except (serial.SerialException, OSError, ValueError) as err:
                self.last_error = f"cannot open {url}: {err}"
                continue
            try:
                hello = self._handshake(ser)
                if hello is None:
                    self.last_error = f"{url}: no HELLO within {self.config.hello_timeout_s:.1f} s"
            except (serial.SerialException, OSError) as err:
                self.last_error = f"{url}: {err}"
                hello = None
            if hello is None:
                try:
                    ser.close()
                except (serial.SerialException, OSError):
                    pass
                continue
            if hello.protocol_version != p.PROTOCOL_VERSION:
                self.last_error = f"{url}: gateway speaks protocol v{hello.protocol_version}, we speak v{p.PROTOCOL_VERSION}"
                ser.close()
                continue
            why = refusal(hello, self.peer) if self.peer is not None else ""
            if why:
                self._refuse(url, why)
                ser.close()
                continue
            self._serial = ser
            self.port = url
            self._on_hello(hello)
            self.stats.connects += 1
            self._log.info(f"gateway {self.name}: connected on {url} (firmware {hello.firmware_id}, "
                           f"modules {list(hello.modules)}, window {self._window})")
            return True
        return False

    def _refuse(self, url: str, why: str) -> None:
        """A HELLO from another gateway than ours: count it, say so at ERROR (once per reason)."""
        self.peers_refused += 1
        self.last_error = f"{url}: peer refused: {why}"
        if self.last_error != self._reported:
            self._reported = self.last_error
            self._log.error(f"gateway {self.name}: refusing the peer on {url}: {why}; no command "
                            "written (retrying with backoff; logged again when the reason changes)")

    def _on_hello(self, hello: p.Hello) -> None:
        """(Re)initialise after a HELLO: the gateway forgot its queue and poll rates."""
        self.hello = hello
        self.rate_confirmed = False
        self._corrupt_base += self._decoder.stats.dropped
        self._decoder = p.Decoder()
        now = time.monotonic()
        with self._lock:
            self._window = max(1, min(hello.window, p.command_window()))
            # everything in flight is lost with the gateway's RAM. Not replayed (it may be
            # stale by now): it fails, and its sender decides. Safe commands go again.
            lost = sorted(self._inflight.values(), key=lambda c: c.sent_at)
            self._inflight.clear()
            dropped = [c for c in lost if c.kind != "TelemetryRate" and not self.is_safe(c.body)]
            for c in reversed(lost):
                if c.kind != "TelemetryRate" and self.is_safe(c.body):
                    self._queue.appendleft(c)
            for old in [c for c in self._queue if c.kind == "TelemetryRate"]:
                self._queue.remove(old)
            for c in self._queue:
                if self.is_safe(c.body):
                    c.deadline = max(c.deadline, now + self.config.command_timeout_s)
            # the poll rate is a command like any other (docs/protocol.md): acknowledged, retried
            # until acked or timed out, and the first thing the gateway hears after its HELLO
            self._queue.appendleft(self._new_pending(
                p.BROADCAST_MODULE, p.TelemetryRate(self.config.telemetry_period_ms), self._on_rate_done))
        for c in dropped:
            self.stats.commands_dropped_on_reset += 1
            self._finish(c, CommandOutcome.NOT_REPLAYED, "gateway reset while in flight: not replayed")
        self.epoch += 1
        self.connected.set()
        self._pump()

    def _on_rate_done(self, outcome: CommandOutcome, why: str) -> None:
        if outcome.ok:
            self.rate_confirmed = True
        else:
            self.rate_confirmed = False
            self._log.warning(f"gateway {self.name}: telemetry rate {self.config.telemetry_period_ms} ms "
                              f"not confirmed ({why}); the gateway keeps its own rate")

    def _new_pending(self, module: int, body: p.Body, on_done: DoneCallback | None,
                     t_request: float | None = None) -> _Pending:
        """A command with the next sequence number, encoded, due within command_timeout_s
        (caller holds the lock)."""
        self._seq = (self._seq + 1) & 0xFFFF or 1
        return _Pending(self._seq, module, body, p.encode_frame(self._seq, module, body),
                        time.monotonic() + self.config.command_timeout_s, on_done,
                        t_request if t_request is not None else math.nan, kind=type(body).__name__)

    def _disconnect(self, why: str) -> None:
        # Bug 14.6: at every stop the peer (the fake hardware of the same launch; a gateway
        # whose USB goes with the same Ctrl-C) closes its end together with us, and "link lost
        # ... reconnecting" was logged through an already invalid rosout. A loss our own stop
        # follows within stop_grace_s is that stop: no warning, no reconnect.
        if self.connected.is_set() and not self._stop.wait(self.config.stop_grace_s):
            self.stats.disconnects += 1
            self._log.warning(f"gateway {self.name}: link lost ({why}); reconnecting")
        self.connected.clear()
        self.last_error = why
        self._close_port()
        # what was queued or in flight for this link is not replayed after the reconnect
        with self._lock:
            pend = sorted(self._inflight.values(), key=lambda c: c.sent_at) + list(self._queue)
            self._inflight.clear()
            self._queue.clear()
            keep = [c for c in pend if self.is_safe(c.body)]
            self._queue.extend(keep)
        for c in pend:
            if not self.is_safe(c.body) and c.kind != "TelemetryRate":
                self.stats.commands_dropped_on_reset += 1
                self._finish(c, CommandOutcome.NOT_REPLAYED, f"link lost ({why}): not replayed after the reconnect")

    def _run(self) -> None:
        backoff = self.config.backoff_initial_s
        while not self._stop.is_set():
            if self._serial is None:
                if self._connect():
                    backoff = self.config.backoff_initial_s
                    self._reported = ""
                else:
                    self._report_failure()
                    self._expire(time.monotonic())
                    self._stop.wait(backoff)
                    backoff = min(backoff * 2.0, self.config.backoff_max_s)
                    continue
            ser = self._serial
            try:
                data = ser.read(max(1, _in_waiting(ser))) if ser is not None else b""
            except (serial.SerialException, OSError, TypeError, AttributeError) as err:
                self._disconnect(f"read failed: {err}")
                continue
            if self._write_failed.is_set():
                self._write_failed.clear()
                self._disconnect(self.last_error)
                continue
            now = time.monotonic()
            if data:
                self.stats.bytes_rx += len(data)
                for frame in self._decoder.feed(data):
                    self._dispatch(frame, now)
            self._retransmit(now)
            self._expire(now)
            self._pump()

    def _dispatch(self, frame: p.Frame, now: float) -> None:
        self.stats.frames_rx += 1
        body = frame.body
        if isinstance(body, p.Telemetry):
            if not self._dup.is_new(frame.module, body.sequence):
                self.stats.telemetry_duplicates += 1
                return
            self.stats.telemetry_rx += 1
            self._last_rx[frame.module] = now
            with self._lock:
                cbs = list(self._callbacks)
            for cb in cbs:
                try:
                    cb(frame.module, body, now)
                except Exception:
                    self._log.error(f"telemetry callback failed: {traceback.format_exc()}")
        elif isinstance(body, (p.Ack, p.Nack)):
            with self._lock:
                cmd = self._inflight.pop(frame.seq, None)
            if cmd is None:
                self.stats.ack_duplicates += 1
                return
            if isinstance(body, p.Ack):
                self._finish(cmd, CommandOutcome.ACKNOWLEDGED, "acknowledged")
                return
            self.stats.nacks += 1
            if body.reason in (p.NackReason.RADIO_LOST, p.NackReason.QUEUE_FULL) and now < cmd.deadline:
                self.stats.command_resends += 1
                with self._lock:
                    self._queue.appendleft(cmd)
            else:
                self._finish(cmd, CommandOutcome.REFUSED, f"gateway refused: {body.reason.name}")
        elif isinstance(body, p.ModuleStatus):
            self.module_status[frame.module] = body
        elif isinstance(body, p.GatewayStatus):
            self.gateway_status = body
        elif isinstance(body, p.Hello):
            why = refusal(body, self.peer) if self.peer is not None else ""
            if why:  # another gateway behind our port now: not one more command to it
                self.connected.clear()
                self._refuse(self.port, why)
                self._disconnect(self.last_error)
                return
            self.stats.gateway_resets += 1
            self._log.warning(f"gateway {self.name}: unexpected HELLO (gateway reset); re-initialising")
            self._on_hello(body)

    def _retransmit(self, now: float) -> None:
        with self._lock:
            late = [c for c in self._inflight.values() if now - c.sent_at > self.config.ack_timeout_s]
            dead = []
            for c in late:
                del self._inflight[c.seq]
                if now < c.deadline:
                    self.stats.command_resends += 1
                    self._queue.appendleft(c)
                else:
                    dead.append(c)
        for c in dead:  # outside the lock, like every outcome: a sender's callback may take its own
            self._finish(c, CommandOutcome.TIMED_OUT,
                         f"not acknowledged within {self.config.command_timeout_s:.1f} s")

    def _expire(self, now: float) -> None:
        up = self.connected.is_set()
        with self._lock:
            # a safe command waits for a lost link (its deadline restarts at the reconnect)
            dead = [c for c in self._queue if now >= c.deadline and (up or not self.is_safe(c.body))]
            for c in dead:
                self._queue.remove(c)
        for c in dead:
            self._finish(c, CommandOutcome.TIMED_OUT, f"not delivered within {self.config.command_timeout_s:.1f} s "
                                   f"({self.last_error or 'link busy'})")

    @property
    def decoder_stats(self) -> p.DecoderStats:
        """Frames accepted / dropped by this link's decoder (current connection)."""
        return self._decoder.stats

    @property
    def corrupt_frames(self) -> int:
        """Serial frames dropped (bad CRC, framing, length, version) since the link was created."""
        return self._corrupt_base + self._decoder.stats.dropped
