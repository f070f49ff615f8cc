"""The agent's outbox: detections stay here (SQLite, on disk) until the coordinator acknowledges them.

Also keeps the robot's last pose, so an agent restarted mid-mission (kill -9) goes on from where its robot is.
Sequence numbers continue across restarts, so (robot, seq) stays unique.

The pose, written every tick, has a SQLite file of its own beside the outbox's (`<outbox>-pose.sqlite`): one
row, no journal, no sync, held by this process alone. A write is then one page written in place (about a third
of the outbox's WAL commit, which was about a tenth of an agent's callback thread in lockstep); after a kill -9
it holds the row of the last write or of the one before (the row's page is written in one call), and a file
left unreadable (a power cut mid-write) is started afresh: the pose is a convenience for a restart, the
detections are what must not be lost, and they stay in the outbox's WAL file. (A pose saved by a version that
kept it in the outbox's file is not read.)
"""

from __future__ import annotations

import logging
import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path

from shared.messages import Detection

log = logging.getLogger("swarm.agent.outbox")
POSE_SUFFIX = "-pose.sqlite"  # the pose file: the outbox file's name with this in place of ".sqlite"
BACKOFF_START_S = 0.5
BACKOFF_MAX_S = 5.0


@dataclass
class Pending:
    det: Detection
    next_send_s: float
    backoff_s: float


class Outbox:
    """Unacknowledged detections, persisted; `due(now)` gives those to (re)send, with exponential back-off."""

    def __init__(self, path: str | Path, robot: str):
        self.robot = robot
        self.lock = threading.Lock()
        self.db = sqlite3.connect(str(path), check_same_thread=False, isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.execute(
            "CREATE TABLE IF NOT EXISTS outbox (seq INTEGER PRIMARY KEY, payload BLOB NOT NULL, acked INTEGER NOT NULL)"
        )
        self.pose_path = Path(path).with_name(Path(path).stem + POSE_SUFFIX)
        self.pose_db = self._open_pose()
        self._saved: tuple | None = None  # the pose row last written
        row = self.db.execute("SELECT COALESCE(MAX(seq), -1) FROM outbox").fetchone()
        self.next_seq = int(row[0]) + 1
        self.pending: dict[int, Pending] = {}
        for seq, payload in self.db.execute("SELECT seq, payload FROM outbox WHERE acked = 0 ORDER BY seq"):
            self.pending[seq] = Pending(Detection.decode(payload), 0.0, BACKOFF_START_S)

    def add(self, make) -> Detection:
        """Store a new detection built by `make(seq)`; it is due at once."""
        with self.lock:
            seq = self.next_seq
            self.next_seq += 1
            det = make(seq)
            self.db.execute("INSERT INTO outbox (seq, payload, acked) VALUES (?, ?, 0)", (seq, det.encode()))
            self.pending[seq] = Pending(det, 0.0, BACKOFF_START_S)
            return det

    def due(self, now_s: float) -> list[Detection]:
        """Detections to send now; each one's next try backs off (0.5 s doubling to 5 s) until acknowledged."""
        out = []
        with self.lock:
            for p in self.pending.values():
                if p.next_send_s <= now_s:
                    out.append(p.det)
                    p.next_send_s = now_s + p.backoff_s
                    p.backoff_s = min(BACKOFF_MAX_S, p.backoff_s * 2)
        return out

    def ack(self, seq: int) -> bool:
        with self.lock:
            if self.pending.pop(seq, None) is None:
                return False
            self.db.execute("UPDATE outbox SET acked = 1 WHERE seq = ?", (seq,))
            return True

    def __len__(self) -> int:
        with self.lock:
            return len(self.pending)

    def _open_pose(self) -> sqlite3.Connection:
        """The pose file, opened for this process alone; a file that is not a readable database is started
        afresh (one locked by another agent of this robot, or an I/O error, raises)."""
        try:
            return self._connect_pose()
        except sqlite3.OperationalError:
            raise
        except sqlite3.DatabaseError as e:
            log.warning("%s: the saved pose in %s cannot be read (%s): starting without it", self.robot,
                        self.pose_path, e)
            self.pose_path.unlink(missing_ok=True)
            return self._connect_pose()

    def _connect_pose(self) -> sqlite3.Connection:
        db = sqlite3.connect(str(self.pose_path), check_same_thread=False, isolation_level=None, timeout=1.0)
        try:
            db.execute("PRAGMA locking_mode=EXCLUSIVE")
            db.execute("PRAGMA journal_mode=OFF")
            db.execute("PRAGMA synchronous=OFF")
            db.execute("CREATE TABLE IF NOT EXISTS pose (id INTEGER PRIMARY KEY CHECK (id = 0), x REAL, y REAL, "
                       "phi REAL, distance_m REAL, task_id TEXT)")
            db.execute("SELECT COUNT(*) FROM pose").fetchone()
        except sqlite3.DatabaseError:
            db.close()
            raise
        return db

    def save_pose(self, x: float, y: float, phi: float, distance_m: float, task_id: str) -> None:
        """The robot's pose now (every tick; a robot standing still writes nothing)."""
        row = (x, y, phi, distance_m, task_id)
        with self.lock:
            if row == self._saved:
                return
            self.pose_db.execute("INSERT OR REPLACE INTO pose (id, x, y, phi, distance_m, task_id) "
                                 "VALUES (0, ?, ?, ?, ?, ?)", row)
            self._saved = row

    def load_pose(self) -> tuple[float, float, float, float] | None:
        with self.lock:
            row = self.pose_db.execute("SELECT x, y, phi, distance_m FROM pose WHERE id = 0").fetchone()
        return None if row is None else (float(row[0]), float(row[1]), float(row[2]), float(row[3]))

    def close(self) -> None:
        with self.lock:
            self.db.close()
            self.pose_db.close()
