"""The audit log: one JSON object per line (JSONL), written while the car drives.

The format is stable and documented in ``docs/audit-log.md``; ``policyllm replay`` reads it.
Every line is an object with a ``record`` field:

- ``header``  (first line): format name and version, profile, track, backend, model, settings,
  the parameter space, the initial parameter set and the scripted instructions;
- ``cycle``   one decision period: the state window, the decision, the tuner (retrieved
  memories with scores, prompt, raw model output, parsed proposal), the guard's verdict, the
  committed diff and the latencies;
- ``event``   something outside a cycle: a new instruction, a profile reload (accepted or
  refused), the retrieval falling back, the MPC braking after failed solves;
- ``summary`` (last line): laps, crashes, metrics, counts, latencies.

Numbers that are not finite are written as ``null`` (JSON has no NaN). Writes are line-buffered
and flushed per record, so a log cut short by a crash still parses line by line.
"""

from __future__ import annotations

import json
import math
import threading
from collections.abc import Iterator, Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import IO, Any

__all__ = [
    "AUDIT_FORMAT",
    "AUDIT_VERSION",
    "RECORD_KINDS",
    "AuditLog",
    "AuditFormatError",
    "read_audit_log",
    "jsonable",
]

AUDIT_FORMAT = "policyllm-audit"
AUDIT_VERSION = 1
RECORD_KINDS = ("header", "cycle", "event", "summary")


class AuditFormatError(ValueError):
    """A line of an audit log is not JSON or not a record of this format."""


def jsonable(value: Any) -> Any:
    """Plain JSON data from dataclasses, pydantic models, numpy values, tuples and paths;
    NaN and infinities become None."""
    if value is None or isinstance(value, bool | str | int):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if hasattr(value, "model_dump") and not isinstance(value, type):
        return jsonable(value.model_dump(mode="json"))
    if is_dataclass(value) and not isinstance(value, type):
        to_dict = getattr(value, "to_dict", None)
        return jsonable(to_dict() if callable(to_dict) else asdict(value))
    if isinstance(value, Mapping):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple | set | frozenset):
        return [jsonable(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    item = getattr(value, "item", None)
    if callable(item):  # numpy scalars
        return jsonable(item())
    tolist = getattr(value, "tolist", None)
    if callable(tolist):  # numpy arrays
        return jsonable(tolist())
    return str(value)


class AuditLog:
    """Appends records to a JSONL file (or any text stream); thread-safe.

    ``AuditLog(None)`` is a no-op log that still counts records, so callers need no branches.
    """

    def __init__(self, target: str | Path | IO[str] | None) -> None:
        self._lock = threading.Lock()
        self._own = False
        self._stream: IO[str] | None
        self.path: Path | None = None
        if target is None:
            self._stream = None
        elif isinstance(target, str | Path):
            self.path = Path(target)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._stream = open(self.path, "w", encoding="utf-8", buffering=1)  # noqa: SIM115
            self._own = True
        else:
            self._stream = target
        self.counts: dict[str, int] = dict.fromkeys(RECORD_KINDS, 0)

    def write(self, record: str, **fields: Any) -> dict[str, Any]:
        """Write one record of kind ``record``; returns the JSON-ready object written."""
        if record not in RECORD_KINDS:
            raise ValueError(f"unknown audit record kind {record!r}; known: {RECORD_KINDS}")
        data = {"record": record, **jsonable(fields)}
        if record == "header":
            data = {"record": record, "format": AUDIT_FORMAT, "version": AUDIT_VERSION,
                    **{k: v for k, v in data.items() if k != "record"}}
        line = json.dumps(data, separators=(",", ":"), allow_nan=False)
        with self._lock:
            self.counts[record] += 1
            if self._stream is not None:
                self._stream.write(line + "\n")
                self._stream.flush()
        return data

    def close(self) -> None:
        with self._lock:
            if self._own and self._stream is not None:
                self._stream.close()
            self._stream = None

    def __enter__(self) -> AuditLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def iter_audit_log(path: str | Path) -> Iterator[dict[str, Any]]:
    """Records of an audit log, in order; raises AuditFormatError naming file and line."""
    file = Path(path)
    try:
        handle = open(file, encoding="utf-8")  # noqa: SIM115
    except OSError as exc:
        raise AuditFormatError(f"{file}: cannot read the audit log: {exc}") from None
    with handle:
        for number, line in enumerate(handle, start=1):
            if not line.strip():
                continue
            try:
                data = json.loads(line)
            except json.JSONDecodeError as exc:
                raise AuditFormatError(f"{file}:{number}: not JSON: {exc.msg}") from None
            if not isinstance(data, dict) or data.get("record") not in RECORD_KINDS:
                raise AuditFormatError(
                    f"{file}:{number}: not an audit record (needs 'record' in {RECORD_KINDS})"
                )
            if number == 1 and (data["record"] != "header" or data.get("format") != AUDIT_FORMAT):
                raise AuditFormatError(f"{file}:1: the first line must be a {AUDIT_FORMAT} header")
            if data["record"] == "header" and data.get("version") != AUDIT_VERSION:
                raise AuditFormatError(
                    f"{file}:{number}: audit format version {data.get('version')!r} is not "
                    f"supported (this reader knows version {AUDIT_VERSION})"
                )
            yield data


def read_audit_log(path: str | Path) -> list[dict[str, Any]]:
    """Every record of an audit log (see :func:`iter_audit_log`)."""
    return list(iter_audit_log(path))
