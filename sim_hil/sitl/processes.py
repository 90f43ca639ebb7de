"""Child processes of a SITL run: started with their own log, watched, always torn down.

Every child gets its own session (so a Ctrl-C in the terminal reaches only the supervisor,
which then stops the children in order), its stdout and stderr in one log file, and a
readiness line to wait for. Teardown is SIGTERM, a grace period, then SIGKILL, by PID, for
every process this supervisor started and for nothing else. A child that dies early is
reported with its name, exit code and the tail of its log.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO, Self

from onboard.cli import DIE_WITH_PARENT_ENV


class ChildFailedError(Exception):
    """A child process exited (or never became ready); carries what a user needs to see."""

    def __init__(self, name: str, returncode: int | None, log_tail: str, why: str) -> None:
        self.name, self.returncode, self.log_tail, self.why = name, returncode, log_tail, why
        code = "still running" if returncode is None else f"exit code {returncode}"
        super().__init__(f"{name}: {why} ({code})\n--- last lines of its log ---\n{log_tail}")


def swarm_argv(*args: str) -> list[str]:
    """Run a ``swarm`` subcommand with this interpreter (no reliance on PATH)."""
    return [sys.executable, "-m", "onboard.cli", *args]


@dataclass
class Child:
    name: str
    argv: list[str]
    log_path: Path
    process: subprocess.Popen[bytes] | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    def start(self, env: dict[str, str] | None = None) -> None:
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._log = self.log_path.open("wb")
        self.process = subprocess.Popen(  # noqa: S603 - argv built by swarm_argv
            self.argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
            env=env,
        )

    @property
    def pid(self) -> int | None:
        return None if self.process is None else self.process.pid

    def returncode(self) -> int | None:
        return None if self.process is None else self.process.poll()

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""

    def tail(self, lines: int = 15) -> str:
        return "\n".join(self.log_text().splitlines()[-lines:])

    def wait_for(self, pattern: str, timeout_s: float) -> re.Match[str]:
        """Block until the log has a line matching ``pattern``; fail if the child dies."""
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            match = regex.search(self.log_text())
            if match:
                return match
            if self.returncode() is not None:
                raise ChildFailedError(
                    self.name, self.returncode(), self.tail(), "exited before it was ready"
                )
            if time.monotonic() > deadline:
                raise ChildFailedError(
                    self.name, None, self.tail(), f"not ready after {timeout_s:.0f} s"
                )
            time.sleep(0.05)

    def send_go(self) -> None:
        """The crew's go to a waiting agent (SIGUSR1; its start.trigger is signal)."""
        proc = self.process
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGUSR1)

    def terminate(self) -> None:
        """Ask the child to stop (SIGTERM); ``stop`` waits for it."""
        proc = self.process
        if proc is not None and proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                proc.send_signal(signal.SIGTERM)

    def stop(self, grace_s: float) -> int | None:
        """SIGTERM, wait up to grace_s, then SIGKILL. Returns the exit code."""
        proc = self.process
        if proc is None:
            return None
        if proc.poll() is None:
            self.terminate()
            try:
                proc.wait(timeout=grace_s)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=5.0)
        if self._log is not None:
            self._log.close()
            self._log = None
        return proc.returncode


class Supervisor:
    """Owns the children of one run; ``with`` guarantees they are all gone afterwards."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []

    def start(self, name: str, argv: list[str]) -> Child:
        child = Child(name, argv, self.log_dir / f"{name}.log")
        env = dict(os.environ, PYTHONUNBUFFERED="1", **{DIE_WITH_PARENT_ENV: str(os.getpid())})
        child.start(env)
        self.children.append(child)
        return child

    def first_failure(self) -> ChildFailedError | None:
        for child in self.children:
            code = child.returncode()
            if code is not None:
                return ChildFailedError(child.name, code, child.tail(), "exited during the run")
        return None

    def stop_all(self, grace_s: float = 20.0) -> dict[str, int | None]:
        """Stop the agents together first (they hand their vehicles back), then the others in
        reverse start order, so the ground station records the hand-back and the vehicles
        outlive their agents. A child still running after grace_s is killed."""
        agents = [c for c in self.children if c.name.startswith("agent-")]
        for child in agents:  # all at once: one agent stopping must not strand the others
            child.terminate()
        codes = {child.name: child.stop(grace_s) for child in agents}
        for child in reversed(self.children):
            if child not in agents:
                codes[child.name] = child.stop(grace_s)
        return codes

    def pids(self) -> list[int]:
        return [c.pid for c in self.children if c.pid is not None]

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop_all()
