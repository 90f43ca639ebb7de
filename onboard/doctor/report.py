"""A preflight check's result, and how ``swarm doctor`` prints it.

Every check ends in one verdict: PASS, WARN (the robot can fly, but look), FAIL (do not fly:
the exit code is non-zero) or SKIP (not run: asked to skip, or a check it depends on failed).
A FAIL or WARN always carries the fix, in the words of the person at the robot.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import StrEnum

import click


class Verdict(StrEnum):
    PASS = "PASS"  # noqa: S105 - a verdict, not a password
    WARN = "WARN"
    FAIL = "FAIL"
    SKIP = "SKIP"


@dataclass(frozen=True)
class CheckResult:
    """One check: its name, the verdict, what was found, the fix, and supporting lines."""

    check: str
    verdict: Verdict
    summary: str
    fix: str | None = None
    details: tuple[str, ...] = field(default_factory=tuple)

    def lines(self) -> list[str]:
        out = [f"{self.verdict.value:<4}  {self.check:<16} {self.summary}"]
        out += [f"      {line}" for line in self.details]
        if self.fix is not None and self.verdict in (Verdict.FAIL, Verdict.WARN):
            out.append(f"      fix: {self.fix}")
        return out


def passed(check: str, summary: str, details: Iterable[str] = ()) -> CheckResult:
    return CheckResult(check, Verdict.PASS, summary, details=tuple(details))


def failed(check: str, summary: str, fix: str, details: Iterable[str] = ()) -> CheckResult:
    return CheckResult(check, Verdict.FAIL, summary, fix, tuple(details))


def warned(check: str, summary: str, fix: str, details: Iterable[str] = ()) -> CheckResult:
    return CheckResult(check, Verdict.WARN, summary, fix, tuple(details))


def skipped(check: str, why: str) -> CheckResult:
    return CheckResult(check, Verdict.SKIP, why)


def echo_result(result: CheckResult) -> None:
    """Print as soon as a check ends: on the field the slow checks must not look hung."""
    for line in result.lines():
        click.echo(line)


def exit_code(results: Iterable[CheckResult]) -> int:
    """1 if any check failed, else 0 (a WARN does not stop the flight)."""
    return 1 if any(r.verdict is Verdict.FAIL for r in results) else 0
