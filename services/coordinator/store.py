"""The coordinator's state in SQLite (WAL): detections, tasks, work packages, blobs (grids, map), metadata.

One connection, prepared statements (sqlite3 caches them), synchronous=NORMAL: a commit writes the WAL without an
fsync, so it survives a killed process (not a power cut) and costs tens of microseconds. By default every call
commits (so the service may acknowledge a detection as soon as `add_detection` returns); `batch()` groups many
calls in one transaction.
"""

from __future__ import annotations

import json
import sqlite3
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack

from shared.messages import Detection

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS detections (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    robot TEXT NOT NULL, seq INTEGER NOT NULL, stamp_s REAL NOT NULL, kind TEXT NOT NULL,
    x REAL NOT NULL, y REAL NOT NULL, size_m REAL NOT NULL, sigma_m REAL NOT NULL,
    UNIQUE (robot, seq)
);
CREATE TABLE IF NOT EXISTS tasks (
    task_id TEXT PRIMARY KEY, robot TEXT NOT NULL, kind TEXT NOT NULL, state TEXT NOT NULL,
    package_id INTEGER, payload BLOB, updated_s REAL NOT NULL DEFAULT 0
);
CREATE TABLE IF NOT EXISTS packages (
    package_id INTEGER PRIMARY KEY, lanes BLOB NOT NULL, state TEXT NOT NULL, robot TEXT
);
CREATE TABLE IF NOT EXISTS blobs (name TEXT PRIMARY KEY, data BLOB NOT NULL);
"""


@dataclass(frozen=True)
class TaskRow:
    task_id: str
    robot: str
    kind: str
    state: str
    package_id: int | None
    payload: bytes | None
    updated_s: float


@dataclass(frozen=True)
class PackageRow:
    package_id: int
    lanes: tuple[tuple[float, float, float, float], ...]
    state: str
    robot: str | None


@dataclass
class Snapshot:
    """Everything a restarted coordinator needs to resume."""

    meta: dict[str, Any] = field(default_factory=dict)
    detections: list[Detection] = field(default_factory=list)  # in arrival order
    tasks: list[TaskRow] = field(default_factory=list)
    packages: list[PackageRow] = field(default_factory=list)
    blobs: dict[str, bytes] = field(default_factory=dict)

    @property
    def empty(self) -> bool:
        return not (self.meta or self.detections or self.tasks or self.packages or self.blobs)


class Store:
    """SQLite persistence for one mission (one file)."""

    def __init__(self, path: str | Path):
        self.path = str(path)
        if self.path != ":memory:":
            Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        self._db = sqlite3.connect(self.path, isolation_level=None, check_same_thread=False)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=NORMAL")
        self._db.executescript(_SCHEMA)
        self._depth = 0

    # ---- transactions ---------------------------------------------------------------------------------------

    @contextmanager
    def batch(self) -> Iterator[Store]:
        """Group the calls inside in one transaction (committed on exit, rolled back on an exception)."""
        if self._depth == 0:
            self._db.execute("BEGIN")
        self._depth += 1
        try:
            yield self
        except BaseException:
            self._depth -= 1
            if self._depth == 0:
                self._db.execute("ROLLBACK")
            raise
        self._depth -= 1
        if self._depth == 0:
            self._db.execute("COMMIT")

    def _exec(self, sql: str, args: Sequence[Any] = ()) -> sqlite3.Cursor:
        # outside batch(), isolation_level=None makes each statement its own committed transaction
        return self._db.execute(sql, args)

    # ---- detections -----------------------------------------------------------------------------------------

    def add_detection(self, d: Detection) -> bool:
        """Insert-or-ignore on (robot, seq): True if the detection was new."""
        cur = self._exec(
            "INSERT OR IGNORE INTO detections (robot, seq, stamp_s, kind, x, y, size_m, sigma_m) "
            "VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
            (d.robot, d.seq, d.stamp_s, d.kind, d.x, d.y, d.size_m, d.sigma_m),
        )
        return cur.rowcount == 1

    def detections(self, after_id: int = 0) -> list[tuple[int, Detection]]:
        """(row id, detection) in arrival order, those with row id > after_id."""
        rows = self._exec(
            "SELECT id, robot, seq, stamp_s, kind, x, y, size_m, sigma_m FROM detections WHERE id > ? ORDER BY id",
            (after_id,),
        ).fetchall()
        return [(r[0], Detection(r[1], r[2], r[3], r[4], r[5], r[6], r[7], r[8])) for r in rows]

    def detection_count(self) -> int:
        return int(self._exec("SELECT COUNT(*) FROM detections").fetchone()[0])

    # ---- tasks and packages ---------------------------------------------------------------------------------

    def put_task(
        self,
        task_id: str,
        robot: str,
        kind: str,
        state: str,
        *,
        package_id: int | None = None,
        payload: bytes | None = None,
        updated_s: float = 0.0,
    ) -> None:
        self._exec(
            "INSERT INTO tasks (task_id, robot, kind, state, package_id, payload, updated_s) VALUES (?,?,?,?,?,?,?) "
            "ON CONFLICT(task_id) DO UPDATE SET robot=excluded.robot, kind=excluded.kind, state=excluded.state, "
            "package_id=excluded.package_id, payload=COALESCE(excluded.payload, tasks.payload), "
            "updated_s=excluded.updated_s",
            (task_id, robot, kind, state, package_id, payload, updated_s),
        )

    def set_task_state(self, task_id: str, state: str, updated_s: float = 0.0) -> bool:
        cur = self._exec(
            "UPDATE tasks SET state = ?, updated_s = ? WHERE task_id = ?", (state, updated_s, task_id)
        )
        return cur.rowcount == 1

    def put_packages(self, rows: Sequence[PackageRow]) -> None:
        with self.batch():
            for p in rows:
                self._exec(
                    "INSERT OR REPLACE INTO packages (package_id, lanes, state, robot) VALUES (?, ?, ?, ?)",
                    (p.package_id, msgpack.packb([list(ln) for ln in p.lanes]), p.state, p.robot),
                )

    def set_package(self, package_id: int, state: str, robot: str | None) -> bool:
        cur = self._exec(
            "UPDATE packages SET state = ?, robot = ? WHERE package_id = ?", (state, robot, package_id)
        )
        return cur.rowcount == 1

    # ---- blobs and metadata ---------------------------------------------------------------------------------

    def put_blob(self, name: str, data: bytes) -> None:
        self._exec("INSERT OR REPLACE INTO blobs (name, data) VALUES (?, ?)", (name, bytes(data)))

    def get_blob(self, name: str) -> bytes | None:
        row = self._exec("SELECT data FROM blobs WHERE name = ?", (name,)).fetchone()
        return None if row is None else bytes(row[0])

    def put_meta(self, key: str, value: Any) -> None:
        """A JSON-serialisable value under `key`."""
        self._exec("INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)", (key, json.dumps(value)))

    def get_meta(self, key: str, default: Any = None) -> Any:
        row = self._exec("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return default if row is None else json.loads(row[0])

    # ---- resume ---------------------------------------------------------------------------------------------

    def load(self) -> Snapshot:
        snap = Snapshot()
        snap.meta = {k: json.loads(v) for k, v in self._exec("SELECT key, value FROM meta").fetchall()}
        snap.detections = [d for _, d in self.detections()]
        snap.tasks = [
            TaskRow(r[0], r[1], r[2], r[3], r[4], None if r[5] is None else bytes(r[5]), r[6])
            for r in self._exec(
                "SELECT task_id, robot, kind, state, package_id, payload, updated_s FROM tasks ORDER BY rowid"
            ).fetchall()
        ]
        snap.packages = [
            PackageRow(r[0], tuple(tuple(float(v) for v in ln) for ln in msgpack.unpackb(r[1])), r[2], r[3])
            for r in self._exec(
                "SELECT package_id, lanes, state, robot FROM packages ORDER BY package_id"
            ).fetchall()
        ]
        snap.blobs = {r[0]: bytes(r[1]) for r in self._exec("SELECT name, data FROM blobs").fetchall()}
        return snap

    def close(self) -> None:
        if self._db is not None:
            self._db.close()
            self._db = None  # type: ignore[assignment]  # closed: further use is an error

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
