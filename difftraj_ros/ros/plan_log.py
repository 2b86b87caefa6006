"""The planner's MCAP log with its faults handled: a log that cannot be opened or written never
stops planning, is reported, and resumes in a new file when the disk allows.

- A directory that cannot be opened at startup (full disk, read-only, not a directory): the
  node runs without a log; :attr:`PlanLog.fault` says why.
- A write that fails (``OSError``: full disk, file size limit, I/O error): the file is given up
  (closed if possible; a file left without a footer is recoverable with ``difftraj mcap
  recover``), the fault is recorded, and the next write at least :data:`RETRY_S` later tries a
  new file in the same directory.

``report(level, message)`` is told every change (``"error"`` on a fault, ``"ok"`` when logging
resumes); the node turns it into ``/diagnostics`` and its PlanStatus messages. Thread-safe.
"""

import threading
import time
from datetime import datetime, timezone
from pathlib import Path

from difftraj_ros.ros.mcap_log import McapLog

RETRY_S = 5.0   # wait at least this long (monotonic s) after a fault before trying a new file


class PlanLog:
    """One MCAP file per run in ``directory`` ('' = no log), reopened after a fault."""

    def __init__(self, directory, report):
        self.directory = Path(directory) if directory else None
        self._report = report
        self._lock = threading.Lock()
        self._log = None
        self.fault = None          # why the log is not being written now (None: fine, or off)
        self.files = []            # every file this run opened, in order
        self._retry_at = 0.0
        if self.directory is not None:
            with self._lock:
                self._open()

    @property
    def path(self):
        """The file being written (None: no log now)."""
        return self._log.path if self._log is not None else None

    def write(self, records):
        """Write ``[(topic, msg, transient_local, log_time_ns)]`` and flush; a failure is a fault, not an error."""
        if self.directory is None:
            return
        with self._lock:
            if self._log is None:
                if time.monotonic() < self._retry_at or not self._open():
                    return
            try:
                for topic, msg, transient_local, log_time_ns in records:
                    self._log.write(topic, msg, log_time_ns=log_time_ns, transient_local=transient_local)
                self._log.flush()
            except OSError as exc:
                self._fail(f"cannot write {self._log.path}: {exc}; the file is given up (difftraj mcap recover "
                           f"reads it), logging resumes in a new file when possible")

    def close(self):
        """Close the file (complete, with its index); later writes are dropped."""
        with self._lock:
            log, self._log, self.directory = self._log, None, None
            if log is not None:
                try:
                    log.close()
                except OSError as exc:
                    self._report("error", f"cannot close {log.path}: {exc}")

    def _open(self):
        name = datetime.now(timezone.utc).strftime("planner_%Y%m%dT%H%M%S_%fZ.mcap")
        try:
            self._log = McapLog(self.directory / name)
        except OSError as exc:
            self._log = None
            self.fault = f"cannot open a log in {self.directory}: {exc}; planning goes on without a log"
            self._retry_at = time.monotonic() + RETRY_S
            self._report("error", self.fault)
            return False
        self.files.append(self._log.path)
        if self.fault is not None:
            self.fault = None
            self._report("ok", f"logging resumed in {self._log.path}")
        return True

    def _fail(self, reason):
        log, self._log = self._log, None
        try:
            log.close()
        except (OSError, ValueError):
            pass   # the disk refused the footer too: the file stays recoverable
        self.fault = reason
        self._retry_at = time.monotonic() + RETRY_S
        self._report("error", reason)
