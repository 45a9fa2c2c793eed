"""The results file (``--out results.jsonl``): one JSON line per finished episode, resumable.

Lines, in the order they were written:

* ``{"format": "activeclass-episodes", "version": 1}`` -- the first line;
* ``{"job": NAME, "describe": {...}}`` -- once per job, before its episodes: the problem,
  the planner, the seed and the fixed true model (:meth:`EpisodeJob.describe
  <activeclass_ros.scaleout.jobs.EpisodeJob.describe>`);
* ``{"job": NAME, "episode": k, "seed": s, "outcome": ..., "true_model": ..., "true_value": ...,
  "value": ..., "cost": ..., "steps": ..., "latencies": [...], "planning_times": [...],
  "simulations": ...}`` -- one finished episode: its seed stream ``(s, k)`` and every field of
  :class:`~activeclass_ros.core.episode.EpisodeResult` (floats round-trip exactly).

Each line is appended with one ``write`` of the whole line on a file opened for appending,
as the episode's task completes, so an interrupted run leaves only whole lines (a torn last
line, from a crash during that write, is dropped when the file is resumed).  A new file is
created with its first line atomically (:func:`~activeclass_ros.files.outputs.safe_output`);
an existing one is never replaced without ``force`` and is continued with ``resume``, which
refuses a file whose jobs were run with other settings.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Iterable

from ..files.outputs import check_output, safe_output
from ..core.episode import EpisodeResult
from ..core.outcome import Outcome
from .jobs import EpisodeJob

FORMAT = "activeclass-episodes"
VERSION = 1


def _normal(value):
    """``value`` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(value))


class ResultsFile:
    """A results file to append finished episodes to (opened on the first :meth:`declare`)."""

    def __init__(self, path: str | Path, *, resume: bool = False, force: bool = False):
        self.path = Path(path)
        self.resume = resume and self.path.exists()
        if not self.resume:
            check_output(self.path, force=force)
        self._force = force
        self._fd: int | None = None
        self._jobs: dict[str, dict] = {}
        self._episodes: dict[tuple[str, int], EpisodeResult] = {}

    def declare(self, jobs: Iterable[EpisodeJob]) -> dict[tuple[str, int], EpisodeResult]:
        """Record ``jobs`` (a job already in the file must have the same settings) and return
        the episodes the file already holds for them, keyed by ``(job name, index)``."""
        if self._fd is None:
            self._open()
        names = set()
        for job in jobs:
            names.add(job.name)
            described = _normal(job.describe())
            if job.name in self._jobs:
                if self._jobs[job.name] != described:
                    changed = sorted(k for k in described if described[k] != self._jobs[job.name].get(k))
                    raise ValueError(f"{self.path}: job {job.name!r} was run with other settings "
                                     f"({', '.join(changed)}); give another --out, or --force to start afresh")
            else:
                self._write({"job": job.name, "describe": described})
                self._jobs[job.name] = described
        return {key: result for key, result in self._episodes.items() if key[0] in names}

    def append(self, job: EpisodeJob, index: int, result: EpisodeResult) -> None:
        """Append one finished episode (one line, one write)."""
        self._write({"job": job.name, "episode": index, "seed": job.seed, "outcome": result.outcome.name,
                     "true_model": result.true_model, "true_value": result.true_value, "value": result.value,
                     "cost": result.cost, "steps": result.steps, "latencies": list(result.latencies),
                     "planning_times": list(result.planning_times), "simulations": result.simulations})
        self._episodes[(job.name, index)] = result

    def close(self) -> None:
        if self._fd is not None:
            os.fsync(self._fd)
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> "ResultsFile":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ internals
    def _write(self, record: dict) -> None:
        line = (json.dumps(record) + "\n").encode()
        if os.write(self._fd, line) != len(line):
            raise OSError(f"{self.path}: short write (disk full?)")

    def _open(self) -> None:
        if self.resume:
            whole = self._read()
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)
            os.truncate(self.path, whole)  # drop a torn last line
        else:
            with safe_output(self.path, force=self._force) as temporary:
                temporary.write_text(json.dumps({"format": FORMAT, "version": VERSION}) + "\n")
            self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND)

    def _read(self) -> int:
        """Load the file's jobs and episodes; returns the length of its whole lines."""
        data = self.path.read_bytes()
        whole = data.rfind(b"\n") + 1
        lines = data[:whole].decode().splitlines()
        for number, text in enumerate(lines, 1):
            where = f"{self.path}:{number}"
            try:
                record = json.loads(text)
            except json.JSONDecodeError as err:
                record = err
            if number == 1:
                if record != {"format": FORMAT, "version": VERSION}:
                    raise ValueError(f"{where}: not an {FORMAT} file (version {VERSION})")
            elif isinstance(record, json.JSONDecodeError):
                raise ValueError(f"{where}: not a JSON line ({record})")
            elif "describe" in record:
                self._jobs[record["job"]] = record["describe"]
            elif record.get("job") not in self._jobs:
                raise ValueError(f"{where}: an episode of the undeclared job {record.get('job')!r}")
            else:
                try:
                    result = EpisodeResult(Outcome[record["outcome"]], record["true_model"], record["true_value"],
                                           record["value"], record["cost"], record["steps"],
                                           tuple(record["latencies"]), tuple(record["planning_times"]),
                                           record["simulations"])
                except KeyError as err:
                    raise ValueError(f"{where}: an episode line without {err}") from None
                self._episodes.setdefault((record["job"], int(record["episode"])), result)
        if not lines:
            raise ValueError(f"{self.path}: empty, not an {FORMAT} file")
        return whole
