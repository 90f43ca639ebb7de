"""What the operator's log says between two scenes: alarms raised and cleared, warnings heard.

The live ground station and the replay export feed the same tracker with snapshots of the
swarm, so a recording replayed in the web view logs what the operator saw live. Views that
keep a log (SwarmRerunView, FoxgloveView) take the news through ``EventLog``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from groundstation.alarms import Alarm, AlarmThresholds, swarm_alarms

if TYPE_CHECKING:
    from drivers.zenoh_link.messages import Severity
    from groundstation.robot_status import RobotStatus


class EventLog(Protocol):
    """A view with a log."""

    def log_alarm(self, time_s: float, alarm: Alarm) -> None: ...

    def log_event(self, time_s: float, robot_id: str, severity: Severity, text: str) -> None: ...


@dataclass
class News:
    """What changed on the operator's log between two scenes."""

    raised: list[Alarm] = field(default_factory=list)
    cleared: list[tuple[str, str]] = field(default_factory=list)  # (robot id, alarm kind)
    warnings: list[tuple[str, str]] = field(default_factory=list)  # (robot id, text)

    def log_to(self, view: EventLog, time_s: float) -> None:
        for alarm in self.raised:
            view.log_alarm(time_s, alarm)
        for robot_id, kind in self.cleared:
            view.log_event(time_s, robot_id, "info", f"cleared: {kind}")
        for robot_id, text in self.warnings:
            view.log_event(time_s, robot_id, "warning", text)


class NewsTracker:
    """Remembers what was logged, and tells what is new in the next snapshot."""

    def __init__(self, thresholds: AlarmThresholds) -> None:
        self._thresholds = thresholds
        self._logged_alarms: set[tuple[str, str]] = set()
        self._logged_warnings: dict[str, tuple[str, ...]] = {}

    def update(self, statuses: list[RobotStatus], now_s: float) -> News:
        """Alarms raised and cleared, and warnings newly heard (the robots' events of
        severity warning or worse, their flags), since the last snapshot."""
        raised = {
            (a.robot_id, str(a.kind)): a
            for robot in swarm_alarms(statuses, now_s, self._thresholds).values()
            for a in robot
        }
        news = News(
            raised=[raised[key] for key in sorted(raised.keys() - self._logged_alarms)],
            cleared=sorted(self._logged_alarms - raised.keys()),
        )
        self._logged_alarms = set(raised)
        for status in statuses:
            before = self._logged_warnings.get(status.robot_id, ())
            news.warnings += [
                (status.robot_id, text) for text in status.warnings if text not in before
            ]
            self._logged_warnings[status.robot_id] = status.warnings
        return news
