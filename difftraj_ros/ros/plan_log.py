"""The planner's MCAP log: split by size and duration, its faults handled.

Files
    ``planner_<UTC time>.mcap`` in the log directory, one after the other (rosbag2's
    ``--max-bag-size`` / ``--max-bag-duration``): before a batch of records is written, the file
    is closed (complete: summary and footer) and a new one opened when the batch would take the
    file past ``split_bytes`` (less :data:`SUMMARY_RESERVE` and the chunk indexes for the summary),
    or when its first message is ``split_duration_ns`` old (node clock). The files are zstd-chunked
    and indexed, one chunk per batch (flushed at its end), so readers seek instead of scanning,
    and a crash loses at most the batch being written. A new file
    starts with the latest transient-local records (the risk map, and the node's configuration in
    force on ``<node>/configuration``: :func:`configuration_msg`), so each file replays alone.
    With ``max_files`` only that many files of this run are kept (oldest removed).

Order and times
    Each record's log time is the node clock when it is written (non-decreasing within a file,
    :class:`~difftraj_ros.ros.mcap_writer.McapLog` enforces it), and its publish time is when the
    message arrived (inputs) or was published (outputs). When the node clock jumps back (sim time:
    a ``/clock`` restarted or rewound) the file is closed and a new one starts at the new time, so
    the records keep their own times and order in each file, and ``report`` says so.

A cap per plan
    :meth:`PlanLog.start_plan` opens a plan's byte budget; records written with ``capped=True``
    after it (the plan's inputs and outputs; never its status) are dropped once the plan's
    records would pass the budget, and :attr:`PlanLog.dropped` names them for the plan's status.

Faults
    - A directory that cannot be opened (full disk, read-only, not a directory): the node runs
      without a log; :attr:`PlanLog.fault` says why.
    - A write that fails (``OSError``: full disk, file size limit, I/O error): the file is given up
      (closed if possible; a file left without a footer is recoverable with ``difftraj mcap
      recover``), the fault is recorded, and the next write at least :data:`RETRY_S` later tries a
      new file in the same directory.
    - No litter: a file none of whose batches reached the disk (a retry on a disk still full) is
      removed when it is given up, as is one whose header could not be written; the fault says
      since when logging is down.

``report(level, message)`` is told every change (``"error"`` on a fault, ``"ok"`` when logging
resumes); the node turns it into ``/diagnostics`` and its PlanStatus messages. Thread-safe.
"""

import json
import threading
import time
from datetime import datetime, timezone
from pathlib import Path

from rclpy.serialization import serialize_message
from std_msgs.msg import String

from difftraj_ros.ros.mcap_schema import type_name_of
from difftraj_ros.ros.mcap_writer import McapLog

RETRY_S = 5.0   # wait at least this long (monotonic s) after a fault before trying a new file
SUMMARY_RESERVE = 64 * 1024   # bytes kept free under split_bytes for the summary written at close
RECORD_OVERHEAD = 40          # bytes of an MCAP message record besides its data (opcode, length, times)


def configuration_msg(values):
    """The ``std_msgs/String`` logged for the parameter ``values`` (``{name: value}``) in force: JSON, which
    ``difftraj mcap replan`` plans with (rclpy's ``array.array`` values as lists)."""
    return String(data=json.dumps(values, sort_keys=True, default=list))


class PlanLog:
    """MCAP files of one run in ``directory`` ('' = no log), split and reopened after a fault.

    A new file starts when a batch would take the current one past ``split_bytes`` or when its
    first message is ``split_duration_ns`` old (0: never); ``max_files``: files of this run kept
    (0: all).
    """

    def __init__(self, directory, report, split_bytes=0, split_duration_ns=0, max_files=0):
        self.directory = Path(directory) if directory else None
        self.split_bytes, self.split_duration_ns, self.max_files = split_bytes, split_duration_ns, max_files
        self._report = report
        self._lock = threading.Lock()
        self._log = None
        self.fault = None          # why the log is not being written now (None: fine, or off)
        self.files = []            # every file this run opened and still keeps, in order
        self._retry_at = 0.0
        self._down_since = None    # UTC time of the first fault since logging last worked
        self._flushed = False      # whether a batch of the current file reached the disk
        self._latched = {}         # topic -> (msg, type name, data, publish time) of the newest transient-local
        self._latched_in_file = set()   # topics whose latched record the current file holds
        self._plan_budget = None   # bytes a plan's capped records may still take (None: no cap)
        self.dropped = []          # topics of the current plan's records dropped by its cap, in order
        if self.directory is not None:
            with self._lock:
                self._open()

    @property
    def path(self):
        """The file being written (None: no log now)."""
        return self._log.path if self._log is not None else None

    def note(self, limit_mib=None):
        """What a status message says of the log: `` [MCAP log: <fault>]`` while it is down, and with
        ``limit_mib`` (the plan's ``log_plan_limit_mib``) the topics this plan's cap dropped; '' when fine."""
        note = f" [MCAP log: {self.fault}]" if self.fault else ""
        if limit_mib is not None and self.dropped:
            note += (f" [MCAP log: {', '.join(self.dropped)} not logged: this plan's records would pass "
                     f"log_plan_limit_mib {limit_mib:g}]")
        return note

    def start_plan(self, limit_bytes):
        """A plan's records begin: its capped records may take ``limit_bytes`` (0: no cap)."""
        with self._lock:
            self._plan_budget, self.dropped = (limit_bytes or None), []

    def write(self, records, now_ns, capped=False):
        """Write ``[(topic, msg, transient_local, publish_time_ns or None)]`` at node time ``now_ns`` and
        flush; a transient-local message already in the file is skipped, and with ``capped`` a record
        past the plan's budget (:meth:`start_plan`) is dropped. A failure is a fault, not an error."""
        if self.directory is None:
            return
        batch = []
        for topic, msg, transient_local, publish_time_ns in records:
            if transient_local:
                latched = self._latched.get(topic)
                if latched is not None and latched[0] is msg and topic in self._latched_in_file:
                    continue
            data = serialize_message(msg)
            if capped and self._plan_budget is not None:
                if len(data) > self._plan_budget:
                    self.dropped.append(topic)
                    continue
                self._plan_budget -= len(data)
            batch.append((topic, msg, type_name_of(msg), data, transient_local,
                          now_ns if publish_time_ns is None else publish_time_ns))
        with self._lock:
            if self._log is None:
                if time.monotonic() < self._retry_at or not self._open():
                    return
            try:
                if self._log.last_log_time_ns is not None and now_ns < self._log.last_log_time_ns:
                    jump_s = (self._log.last_log_time_ns - now_ns) * 1e-9
                    self._split(now_ns)
                    self._report("ok", f"the node clock jumped back {jump_s:.6g} s: the log continues in a new "
                                       f"file, {self.path}")
                elif self._should_split(batch, now_ns):
                    self._split()
                    if self._log is None:
                        return   # the next file could not be opened: a fault, reported
                for topic, msg, type_name, data, transient_local, publish_time_ns in batch:
                    self._log.write_serialized(topic, type_name, data, now_ns, transient_local, publish_time_ns)
                    if transient_local:
                        self._latched[topic] = (msg, type_name, data, publish_time_ns)
                        self._latched_in_file.add(topic)
                self._log.flush()
                self._flushed = True
                if self.fault is not None:   # resumed only once a batch reached the disk
                    self.fault = self._down_since = None
                    self._report("ok", f"logging resumed in {self._log.path}")
            except OSError as exc:
                self._fail(exc)

    def close(self):
        """Close the file (complete, with its summary); later writes are dropped."""
        with self._lock:
            log, self._log, self.directory = self._log, None, None
            if log is not None:
                try:
                    log.close()
                except OSError as exc:
                    self._report("error", f"cannot close {log.path}: {exc}")

    def _should_split(self, batch, now_ns):
        log = self._log
        if log.message_count == 0:
            return False
        if self.split_duration_ns and now_ns - log.first_log_time_ns >= self.split_duration_ns:
            return True
        size = sum(len(data) + len(topic) + RECORD_OVERHEAD for topic, _, _, data, _, _ in batch)
        summary = SUMMARY_RESERVE + log.chunk_index_bytes(size)
        return bool(self.split_bytes) and log.bytes_written + size + summary > self.split_bytes

    def _split(self, start_ns=None):
        """Close the current file and continue in a new one, with the latched records first, logged at
        ``start_ns`` (None: the last log time of the closed file)."""
        log, self._log = self._log, None
        log.close()
        if self._open():
            at = log.last_log_time_ns if start_ns is None else start_ns
            for topic, (_, type_name, data, publish_time_ns) in self._latched.items():
                self._log.write_serialized(topic, type_name, data, at, True, publish_time_ns)
                self._latched_in_file.add(topic)
            self._prune()

    def _prune(self):
        while self.max_files and len(self.files) > self.max_files:
            oldest = self.files.pop(0)
            try:
                oldest.unlink()
            except OSError as exc:
                self._report("error", f"cannot remove the old log {oldest}: {exc}")

    def _open(self):
        name = datetime.now(timezone.utc).strftime("planner_%Y%m%dT%H%M%S_%fZ.mcap")
        try:
            self._log = McapLog(self.directory / name, chunked=True)
        except OSError as exc:
            self._log = None
            self._down(f"cannot open a log in {self.directory}: {exc}; planning goes on without a log")
            return False
        self.files.append(self._log.path)
        self._latched_in_file, self._flushed = set(), False
        return True

    def _fail(self, exc):
        """A write failed with ``exc``: give the file up, or remove it when none of its batches reached the disk."""
        log, self._log = self._log, None
        if log is None:   # closing the full file failed before the next one was opened
            self._down(f"cannot finish the log file: {exc}; logging resumes in a new file when possible")
            return
        if self._flushed:
            try:
                log.close()
            except (OSError, ValueError):
                pass   # the disk refused the footer too: the file stays recoverable
            outcome = "the file is given up (difftraj mcap recover reads it)"
        else:
            log.discard()
            self.files.remove(log.path)
            outcome = "none of it reached the disk: the file is removed"
        self._down(f"cannot write {log.path}: {exc}; {outcome}, logging resumes in a new file when possible")

    def _down(self, reason):
        """Record the fault ``reason`` (with since when logging is down), report it, retry after RETRY_S."""
        if self._down_since is None:
            self._down_since = datetime.now(timezone.utc)
        self.fault = f"{reason} (logging down since {self._down_since:%Y-%m-%d %H:%M:%S} UTC)"
        self._retry_at = time.monotonic() + RETRY_S
        self._report("error", self.fault)
