"""The sampling loop shared by every light chip: conversions, ranging, status, retries.

Each chip module (bh1750, tsl2591, ads1115) says how to talk to its chip: set it up, start
one conversion in a given range, fetch the result when it is ready. ``PolledLightSensor``
turns that into ``onboard.interfaces.LightSensor``:

- Non-blocking. ``read()`` never waits for an integration (up to 600 ms): it starts a
  conversion, and on later calls returns the latest finished sample until the next one is
  ready. Successive calls may therefore return the same sample; its ``timestamp_s`` says
  so, and a consumer must fuse a sample once, not once per call.
- Timestamps come from the clock passed in, at the middle of the light-collecting window
  (start of the conversion + integration / 2): that is the instant the value describes,
  which matters when a blimp moves during a 100-600 ms integration.
- Status. ``saturated`` when the chip is at full scale (the light is only bounded below),
  ``dark`` when the light, after subtracting the calibrated ``dark_lux``, is below one count
  of the range in use or below ``min_lux``; both carry lux NaN, never a plausible number.
- Auto-ranging (drivers.light.ranging) picks the range of the next conversion.
- Bus errors. Every step (setup, start, fetch) is retried ``retries`` times on OSError; if
  it still fails the sample is reported with status ``error`` (a missing sample), the chip
  is set up again from scratch on the next attempt (it may have browned out and lost its
  configuration), and the bus is left alone for ``RECOVERY_INTERVAL_S`` so a missing chip
  does not eat the bus time of the control loop. ``read()`` never raises.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol, TypeVar

from drivers.light.bus import I2CBus
from drivers.light.errors import SensorNotRespondingError, WrongChipError
from drivers.light.ranging import SensorRange, next_range_index
from onboard.interfaces import LightReading, LightStatus

LOG = logging.getLogger("drivers.light")

RECOVERY_INTERVAL_S = 0.5
MIN_STALL_ALLOWANCE_S = 0.05

T = TypeVar("T")
MonotonicClock = Callable[[], float]  # seconds, e.g. time.monotonic


@dataclass(frozen=True)
class ChipResult:
    """One finished conversion as the chip reports it.

    counts: the value that decides saturation and ranging (the largest channel, or |code|).
    raw_lux: the chip's value in lux before the dark offset is subtracted; NaN if saturated.
    saturated: the chip was at full scale (digital or analog).
    """

    counts: int
    raw_lux: float
    saturated: bool


class Chip(Protocol):
    """What PolledLightSensor needs from one chip. Methods may raise OSError (bus errors)."""

    @property
    def name(self) -> str: ...

    @property
    def address(self) -> int: ...

    @property
    def ranges(self) -> Sequence[SensorRange]:
        """The chip's ranges, most sensitive first (drivers.light.ranging)."""
        ...

    @property
    def free_running(self) -> bool:
        """The chip keeps integrating after a conversion (TSL2591), so data may be newer."""
        ...

    def setup(self) -> None:
        """Check the chip's identity and bring it to a known state (raises WrongChipError)."""
        ...

    def start(self, range_index: int) -> None:
        """Begin one conversion in ``ranges[range_index]``."""
        ...

    def fetch(self, range_index: int) -> ChipResult | None:
        """The finished conversion, or None if the chip says it is not finished yet."""
        ...

    def shutdown(self) -> None:
        """Power the chip down."""
        ...


@dataclass(frozen=True)
class LightSample:
    """A reading with what the driver knows about it (``swarm calibrate`` uses raw_lux).

    lux: reported intensity, NaN unless status is "ok" (dark offset already subtracted).
    raw_lux: the chip's value before the dark offset; finite for ok and dark samples.
    counts / range_label / lux_per_count: the conversion and the range it was taken in.
    """

    lux: float
    status: LightStatus
    timestamp_s: float
    raw_lux: float = math.nan
    counts: int | None = None
    range_label: str = ""
    lux_per_count: float = math.nan

    def reading(self) -> LightReading:
        return LightReading(lux=self.lux, status=self.status, timestamp_s=self.timestamp_s)


class ChipIdentityError(Exception):
    """Raised by a chip's setup(): the identification register is not the chip's."""

    def __init__(self, expected_id: int, found_id: int) -> None:
        self.expected_id = expected_id
        self.found_id = found_id
        super().__init__(f"identification 0x{found_id:02x}, expected 0x{expected_id:02x}")


class _StepFailedError(Exception):
    """A step failed after its retries; internal, never leaves PolledLightSensor."""

    def __init__(self, step: str, error: OSError | ChipIdentityError) -> None:
        self.step = step
        self.error = error
        super().__init__(f"{step}: {error}")


class PolledLightSensor:
    """A chip driven as ``onboard.interfaces.LightSensor`` (see the module docstring).

    Constructing it does no I/O; ``open()`` (called by the factory) sets the chip up and
    raises if it is not there. Use as a context manager; ``close()`` powers the chip down
    and closes the bus if the sensor owns it. Not thread-safe: one reader.
    """

    def __init__(
        self,
        chip: Chip,
        clock: MonotonicClock,
        *,
        bus_number: int,
        auto_range: bool,
        start_range_index: int,
        dark_lux: float,
        min_lux: float,
        retries: int,
        owned_bus: I2CBus | None = None,
    ) -> None:
        if not 0 <= start_range_index < len(chip.ranges):
            raise ValueError(f"start_range_index {start_range_index} outside the chip's ranges")
        self.chip = chip
        self._clock = clock
        self._bus_number = bus_number
        self._auto_range = auto_range
        self._range_index = start_range_index
        self._dark_lux = dark_lux
        self._min_lux = min_lux
        self._retries = retries
        self._owned_bus = owned_bus
        self._needs_setup = True
        self._started_at_s: float | None = None
        self._latest: LightSample | None = None
        self._quiet_until_s = -math.inf
        self._failures = 0
        self._closed = False

    # -- lifecycle ---------------------------------------------------------------------

    def open(self) -> PolledLightSensor:
        """Set the chip up and start the first conversion; raises if it does not answer."""
        try:
            self._attempt("setup", self.chip.setup)
            self._needs_setup = False
            self._start(self._clock())
        except _StepFailedError as failure:
            if isinstance(failure.error, ChipIdentityError):
                raise WrongChipError(
                    self._bus_number,
                    self.chip.address,
                    self.chip.name,
                    failure.error.expected_id,
                    failure.error.found_id,
                ) from None
            raise SensorNotRespondingError(
                self._bus_number, self.chip.address, self.chip.name, str(failure.error)
            ) from failure.error
        return self

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._attempt("shutdown", self.chip.shutdown)
        except _StepFailedError as failure:
            LOG.warning("%s: could not power down: %s", self.chip.name, failure)
        finally:
            if self._owned_bus is not None:
                self._owned_bus.close()

    def __enter__(self) -> PolledLightSensor:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # -- sampling ----------------------------------------------------------------------

    @property
    def range(self) -> SensorRange:
        """The range the current (or next) conversion uses."""
        return self.chip.ranges[self._range_index]

    def read(self) -> LightReading:
        return self.sample().reading()

    def sample(self) -> LightSample:
        """The latest sample, taking a new one if a conversion has finished. Never raises."""
        now = self._clock()
        if self._closed or now < self._quiet_until_s:
            return LightSample(math.nan, "error", now)
        try:
            return self._advance(now)
        except _StepFailedError as failure:
            self._fail(now, failure)
            return LightSample(math.nan, "error", now)

    def _advance(self, now: float) -> LightSample:
        if self._needs_setup:
            self._attempt("setup", self.chip.setup)
            self._needs_setup = False
            self._started_at_s = None
        if self._started_at_s is None:
            self._start(now)
            return self._latest_or_missing(now)
        started = self._started_at_s
        rng = self.range
        if now - started < rng.ready_s:
            return self._latest_or_missing(now)
        result = self._attempt("fetch", lambda: self.chip.fetch(self._range_index))
        if result is None:
            if now - started > rng.ready_s + max(rng.ready_s, MIN_STALL_ALLOWANCE_S):
                raise _StepFailedError("fetch", TimeoutError("conversion never finished"))
            return self._latest_or_missing(now)
        sample = self._classify(result, rng, self._window_middle_s(started, now, rng))
        self._latest = sample
        if self._failures:
            LOG.info("%s: reading again after %d failed steps", self.chip.name, self._failures)
            self._failures = 0
        if self._auto_range:
            self._range_index = next_range_index(
                self.chip.ranges, self._range_index, result.counts, result.saturated
            )
        self._started_at_s = None
        try:
            self._start(now)
        except _StepFailedError as failure:
            # The sample just read is good; the next call starts the conversion again.
            LOG.warning("%s: could not start the next conversion: %s", self.chip.name, failure)
        return sample

    def _start(self, now: float) -> None:
        self._attempt("start", lambda: self.chip.start(self._range_index))
        self._started_at_s = now

    def _window_middle_s(self, started: float, now: float, rng: SensorRange) -> float:
        if self.chip.free_running and rng.integration_s > 0.0:
            # The chip kept integrating; the data are from the last cycle that finished.
            cycles = max(1, math.floor((now - started) / rng.integration_s))
            return started + (cycles - 0.5) * rng.integration_s
        return started + 0.5 * rng.integration_s

    def _classify(self, result: ChipResult, rng: SensorRange, timestamp_s: float) -> LightSample:
        def sample(lux: float, status: LightStatus, raw_lux: float) -> LightSample:
            return LightSample(
                lux, status, timestamp_s, raw_lux, result.counts, rng.label, rng.lux_per_count
            )

        if result.saturated or not math.isfinite(result.raw_lux):
            return sample(math.nan, "saturated", math.nan)
        lux = result.raw_lux - self._dark_lux
        # Less than one count above the dark level cannot be told from darkness.
        if lux < max(self._min_lux, rng.lux_per_count):
            return sample(math.nan, "dark", result.raw_lux)
        return sample(lux, "ok", result.raw_lux)

    def _latest_or_missing(self, now: float) -> LightSample:
        return self._latest if self._latest is not None else LightSample(math.nan, "error", now)

    def _fail(self, now: float, failure: _StepFailedError) -> None:
        if self._failures == 0:
            LOG.warning(
                "%s at 0x%02x: %s; reporting missing samples and retrying every %.1f s",
                self.chip.name,
                self.chip.address,
                failure,
                RECOVERY_INTERVAL_S,
            )
        self._failures += 1
        self._needs_setup = True
        self._started_at_s = None
        self._latest = None
        self._quiet_until_s = now + RECOVERY_INTERVAL_S

    def _attempt(self, step: str, operation: Callable[[], T]) -> T:
        """Run one bus step, retrying it on OSError; every step is safe to repeat.

        A wrong identity is not retried (it will not change); while running it counts as a
        failed step like a bus error, since the chip that answered is not the one fitted.
        """
        for attempt in range(self._retries + 1):
            try:
                return operation()
            except OSError as error:
                if attempt == self._retries:
                    raise _StepFailedError(step, error) from error
            except ChipIdentityError as mismatch:
                raise _StepFailedError(step, mismatch) from mismatch
        raise AssertionError("unreachable")
