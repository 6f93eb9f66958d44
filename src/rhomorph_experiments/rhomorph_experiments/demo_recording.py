"""Record a run from a Python launcher (e.g. `make demo`): start `record`, stop it cleanly, say where.

    from rhomorph_experiments.demo_recording import Recording
    with Recording(Path("artifacts/demo_bag")) as rec:   # blocks until the fleet topics are recorded
        ...                                              # the run
    print(f"bag: {rec.bag}")                             # closed, metadata.yaml written
"""
from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from .errors import ScenarioError

FLEET_REGEX = r"^/rhomorph/|^/diagnostics$"


class Recording:
    """`record` as a child process for the duration of a `with` block."""

    def __init__(self, bag: Path, regex: str = FLEET_REGEX, wait_topics: tuple[str, ...] = (),
                 timeout_s: float = 30.0, log: Path | None = None) -> None:
        """Record topics matching `regex` into `bag` (must not exist); wait for `wait_topics` first."""
        self.bag = Path(bag).resolve()
        self.regex = regex
        self.wait_topics = wait_topics
        self.timeout_s = timeout_s
        self.log_path = log or self.bag.with_name(self.bag.name + ".record.log")
        self._proc: subprocess.Popen[bytes] | None = None

    def _log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""

    def __enter__(self) -> Recording:
        """Start the recorder; ScenarioError if it dies or misses a topic before the deadline."""
        from .scenario import _exe

        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with self.log_path.open("wb") as log:
            self._proc = subprocess.Popen([_exe("rhomorph_experiments", "record"), "--regex", self.regex,
                                           "-o", str(self.bag)], stdout=log, stderr=subprocess.STDOUT,
                                          stdin=subprocess.DEVNULL, start_new_session=True)
        deadline = time.monotonic() + self.timeout_s
        while not all(f"recording {t} " in self._log() for t in self.wait_topics):
            if self._proc.poll() is not None:
                raise ScenarioError(f"record exited with {self._proc.returncode}: {self._log()[-1000:]}")
            if time.monotonic() > deadline:
                self.__exit__()
                raise ScenarioError(f"record did not subscribe to {self.wait_topics} within {self.timeout_s} s")
            time.sleep(0.05)
        return self

    def __exit__(self, *exc: object) -> None:
        """SIGINT the recorder and wait for the bag to be closed (SIGKILL after the deadline)."""
        proc, self._proc = self._proc, None
        if proc is None or proc.poll() is not None:
            return
        os.killpg(proc.pid, signal.SIGINT)
        try:
            proc.wait(timeout=self.timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=5)
