"""A recorder killed with SIGKILL loses at most the last second, at 1 and at 1000 msg/s.

The test starts this same file as a child process (``python test_mcap_kill.py PATH RATE``)
that writes pose messages at RATE into an McapLogWriter on PATH, printing
``<seq> <monotonic_s>`` after each write. Once the child has written for a while, the test
kills it with SIGKILL by PID and reads what is on disk: every message the child had written
more than one second before the kill must be there (at 1000 msg/s, counted from its last
write plus 0.2 s if that is earlier: a child starved of CPU before the kill could not
flush). CLOCK_MONOTONIC is system-wide on Linux, so the child's times and the test's kill
time are comparable.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from drivers.mcap_log.errors import TruncatedLogError
from drivers.mcap_log.reader import read_log

LOSS_BOUND_S = 1.0
STARVED_SLACK_S = 0.2
"""At 1000 msg/s a write is due every millisecond: a newest write older than this at the
kill means the child was starved of CPU, not that the writer failed to flush."""


def run_child(path: str, rate_hz: float) -> None:
    """The recorder under test: write poses at ``rate_hz`` until killed."""
    from drivers.mcap_log.writer import McapLogWriter
    from drivers.zenoh_link.messages import PoseMessage

    period_s = 1.0 / rate_hz
    with open(path, "wb") as stream, McapLogWriter(stream) as writer:
        print("ready", flush=True)
        start_s = time.monotonic()
        seq = 0
        while True:
            due_s = start_s + seq * period_s
            if (delay_s := due_s - time.monotonic()) > 0:
                time.sleep(delay_s)
            now_s = time.monotonic()
            writer.write_message(
                PoseMessage(
                    robot_id="b1",
                    seq=seq,
                    timestamp_s=now_s,
                    wall_time_s=time.time(),
                    frame_id="local_ned",
                    north_m=0.0,
                    east_m=0.0,
                    vn_mps=0.0,
                    ve_mps=0.0,
                ),
                log_time_s=time.time(),
            )
            print(seq, now_s, flush=True)
            seq += 1


class ChildOutput:
    """Collects the child's stdout lines on a thread, so waiting never blocks on the pipe."""

    def __init__(self, child: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(child,), daemon=True)
        self._thread.start()

    def _read(self, child: subprocess.Popen[str]) -> None:
        assert child.stdout is not None
        for line in child.stdout:
            if not line.endswith("\n"):
                break  # the kill cut this line mid-write: the child never finished saying it
            with self._changed:
                self.lines.append(line.strip())
                self._changed.notify_all()

    def wait_for(self, predicate: object, timeout_s: float) -> None:
        from waiting import scaled  # here: the child runs this file as a script, without it

        timeout_s = scaled(timeout_s)
        with self._changed:
            if not self._changed.wait_for(lambda: predicate(self.lines), timeout_s):  # type: ignore[operator]
                pytest.fail(f"child did not get there within {timeout_s:.1f} s: {self.lines[-3:]}")

    def join(self) -> None:
        self._thread.join(timeout=10)

    def written(self) -> dict[int, float]:
        """seq -> monotonic time the child had written it."""
        pairs = (line.split() for line in self.lines if line != "ready")
        return {int(seq): float(time_s) for seq, time_s in pairs}


@pytest.mark.slow
@pytest.mark.timeout(60)
@pytest.mark.parametrize(
    ("rate_hz", "run_s", "kill_phase_s"),
    [(1.0, 3.6, 0.0), (1.0, 3.6, 0.7), (1000.0, 2.3, 0.0)],
    ids=["1Hz-at-write", "1Hz-between-writes", "1000Hz"],
)
def test_a_sigkilled_recorder_loses_at_most_the_last_second(
    rate_hz: float, run_s: float, kill_phase_s: float, tmp_path: Path
) -> None:
    path = tmp_path / "killed.mcap"
    child = subprocess.Popen(
        [sys.executable, __file__, str(path), str(rate_hz)],
        stdout=subprocess.PIPE,
        text=True,
        cwd=Path(__file__).resolve().parents[2],
    )
    try:
        output = ChildOutput(child)
        output.wait_for(lambda lines: "ready" in lines, timeout_s=20)
        started_s = time.monotonic()
        output.wait_for(
            lambda lines: len(lines) > 1 and float(lines[-1].split()[1]) >= started_s + run_s,
            timeout_s=run_s + 20,
        )
        # Not a readiness wait: this places the kill between two slow writes, where the
        # youngest message (0.7 s old) has already outlived max_chunk_age_s.
        time.sleep(kill_phase_s)
        killed_s = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait(timeout=10)
    output.join()

    log = read_log(path)
    assert isinstance(log.problem, TruncatedLogError) or log.problem is None
    recovered = sorted(m.sequence for m in log.messages)
    assert recovered == list(range(len(recovered))), "a recovered log is a prefix"
    written = output.written()
    reference_s = killed_s
    if rate_hz >= 1000.0:
        # A child starved just before the kill had no chance to close its last chunk: the
        # bound runs to its last write (plus a little), not to the kill. Each write closes
        # a chunk once it is max_chunk_age_s old, so a writer that does not flush on time
        # still fails. At 1 msg/s the newest write is legitimately up to 1 s old, so the
        # kill time stays the reference there.
        reference_s = min(killed_s, max(written.values()) + STARVED_SLACK_S)
    must_have = [seq for seq, time_s in written.items() if time_s <= reference_s - LOSS_BOUND_S]
    assert must_have, "the child must have written for more than the loss bound"
    assert set(must_have) <= set(recovered), (
        f"lost {len(set(must_have) - set(recovered))} messages older than {LOSS_BOUND_S} s"
    )
    newest_recovered_s = written[recovered[-1]]
    print(
        f"{rate_hz:g} msg/s: wrote {len(written)}, recovered {len(recovered)}, "
        f"newest recovered {killed_s - newest_recovered_s:.3f} s before the kill, "
        f"newest written {killed_s - max(written.values()):.3f} s before it"
    )


if __name__ == "__main__":
    run_child(sys.argv[1], float(sys.argv[2]))
