"""results.csv as the sweep's journal: each finished run's row is appended and flushed as it
completes, so a sweep killed at any instant (SIGKILL included) resumes where it stopped.

DIR/sweep.json, written before the first run, holds the hashes of the spec and of the base
scenario (sim_hil.sweep.spec.spec_digest) and the columns. A restart with the same spec and
--out skips the run_ids already in results.csv; one whose hashes differ is refused, so the
rows of two different sweeps never mix in one file. A kill can leave the last row half
written (no newline yet); it is cut off and that run runs again. When every run is done,
results.csv is rewritten in the runs' order (atomically), so finished sweeps compare equal
whatever order their workers finished in.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Iterable
from dataclasses import fields
from pathlib import Path
from typing import Any, TextIO

from sim_hil.metrics import MissionMetrics
from sim_hil.sweep.run import RunOutcome
from sim_hil.sweep.spec import SweepRun, SweepSpec, yaml_text

RESULTS_FILE = "results.csv"
MANIFEST_FILE = "sweep.json"
ID_COLUMNS = ("run_id", "point", "sample", "seed")
# metrics.json's fields, in its order (MissionMetrics.to_json: the fields, then verdict).
METRIC_COLUMNS = (*(f.name for f in fields(MissionMetrics)), "verdict")
RUN_COLUMNS = ("error", "sim_s")  # why a run could not run; its simulation's wall time [s]


class JournalError(Exception):
    """The output folder holds something this sweep must not write over or mix with."""


def columns(spec: SweepSpec) -> list[str]:
    """results.csv's header: ids, one column per varied key path, metrics, run columns."""
    ids = [c for c in ID_COLUMNS if c != "sample" or spec.random]
    return [*ids, *spec.varied_keys, *METRIC_COLUMNS, *RUN_COLUMNS]


def cell(value: Any) -> str:
    """A value as results.csv writes it: empty for none, shortest round-trip floats, YAML
    for structured grid values (as --set would take them)."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "True" if value else "False"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    if isinstance(value, int | str):
        return str(value)
    if isinstance(value, list | tuple) and all(isinstance(v, str) for v in value):
        return "; ".join(value)
    return yaml_text(value)


def row_of(outcome: RunOutcome, header: list[str]) -> list[str]:
    run = outcome.run
    values: dict[str, Any] = {
        "run_id": run.run_id,
        "point": run.point,
        "sample": run.sample,
        "seed": run.seed,
        **dict(run.values),
    }
    if outcome.metrics is not None:
        values.update(outcome.metrics)
    values["error"] = outcome.error
    values["sim_s"] = round(outcome.sim_s, 4)
    return [cell(values.get(name)) for name in header]


class Journal:
    """The output folder of one sweep: its manifest and its rows, opened for appending."""

    def __init__(
        self, out: Path, spec: SweepSpec, digest: dict[str, str], runs: list[SweepRun]
    ) -> None:
        self.out = out
        self.path = out / RESULTS_FILE
        self.header = columns(spec)
        self.runs = runs
        self.digest = digest
        self.spec = spec
        self._stream: TextIO | None = None
        self._writer: Any = None

    def open(self) -> set[str]:
        """Check the folder (created if missing), cut a half-written last row, and return the
        run_ids done."""
        self.out.mkdir(parents=True, exist_ok=True)
        manifest = self.out / MANIFEST_FILE
        if manifest.exists():
            self._check_manifest(manifest)
        elif self.path.exists():
            raise JournalError(
                f"{self.path} exists but {manifest} does not: not the output of a sweep, or "
                "of one this version cannot check; use another --out"
            )
        else:
            self._write_manifest(manifest)
        done = self._finished_ids() if self.path.exists() else set()
        new_file = not self.path.exists() or self.path.stat().st_size == 0
        self._stream = self.path.open("a", newline="", encoding="utf-8")
        self._writer = csv.writer(self._stream, lineterminator="\n")
        if new_file:
            self._writer.writerow(self.header)
            self._stream.flush()
        return done

    def append(self, outcome: RunOutcome) -> None:
        """Write one finished run's row and flush it to the kernel (it survives a SIGKILL of
        this process; a power cut may still lose the last rows: they run again)."""
        assert self._stream is not None, "open() first"
        self._writer.writerow(row_of(outcome, self.header))
        self._stream.flush()

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def finish(self) -> list[dict[str, str]]:
        """Rewrite results.csv in run order (atomically) and return its rows."""
        self.close()
        rows = {row["run_id"]: row for row in read_rows(self.path)}
        ordered = [rows[run.run_id] for run in self.runs if run.run_id in rows]
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=self.header, lineterminator="\n")
        writer.writeheader()
        writer.writerows(ordered)
        _replace(self.path, text.getvalue())
        return ordered

    def _check_manifest(self, manifest: Path) -> None:
        try:
            stored = json.loads(manifest.read_text())
        except (OSError, ValueError) as exc:
            raise JournalError(f"{manifest}: unreadable ({exc}); use another --out") from exc
        if stored.get("spec_sha256") != self.digest["spec_sha256"]:
            raise JournalError(
                f"{self.out} holds the results of a different sweep spec (seeds, grid, random, "
                "samples, sampling_seed or set differ); use another --out, or delete "
                f"{self.path} and {manifest} to start over"
            )
        if stored.get("scenario_sha256") != self.digest["scenario_sha256"]:
            raise JournalError(
                f"{self.out} holds results of this spec run on a different base scenario (its "
                "file or the --set overrides changed since); use another --out, or delete "
                f"{self.path} and {manifest} to start over"
            )
        if stored.get("columns") != self.header:
            raise JournalError(
                f"{manifest}: its columns differ from this version's; use another --out"
            )

    def _write_manifest(self, manifest: Path) -> None:
        document = {
            **self.digest,
            "spec": self.spec.model_dump(mode="json", by_alias=True),
            "runs": len(self.runs),
            "columns": self.header,
        }
        _replace(manifest, json.dumps(document, indent=2) + "\n")

    def _finished_ids(self) -> set[str]:
        """The run_ids in results.csv, after cutting a last row that a kill left unfinished."""
        raw = self.path.read_bytes()
        if raw and not raw.endswith(b"\n"):
            keep = raw[: raw.rfind(b"\n") + 1]
            with self.path.open("r+b") as stream:
                stream.truncate(len(keep))
        with self.path.open(newline="", encoding="utf-8") as stream:
            reader = csv.reader(stream)
            header = next(reader, None)
            if header is None:
                return set()
            if header != self.header:
                raise JournalError(
                    f"{self.path}: its header differs from this spec's columns; use another --out"
                )
            known = {run.run_id for run in self.runs}
            done = set()
            for line, row in enumerate(reader, start=2):
                if len(row) != len(self.header) or row[0] not in known:
                    raise JournalError(
                        f"{self.path}:{line}: not a row of this sweep; use another --out"
                    )
                done.add(row[0])
        return done


def read_rows(path: Path) -> list[dict[str, str]]:
    """results.csv's rows as text, by column name."""
    with path.open(newline="", encoding="utf-8") as stream:
        return list(csv.DictReader(stream))


def _replace(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` so that a reader (or a kill) sees the old or the new file."""
    partial = path.with_name(path.name + ".partial")
    with partial.open("w", encoding="utf-8", newline="") as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(partial, path)


def pending(runs: Iterable[SweepRun], done: set[str]) -> list[SweepRun]:
    return [run for run in runs if run.run_id not in done]
