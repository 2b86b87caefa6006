"""The planner node's gate: one plan at a time, and why the requests in flight are being stopped (no ROS import).

Every trigger (the replan timer, the ``planner/plan`` service, a ``planner/plan_landing`` goal) enters
through :meth:`PlanGate.enter`. ``closing`` is the one closing state: the reason the node stops its
requests (``"the node is deactivating"``, ``"the node is shutting down"``), or ``""`` while it takes them.
"""

import threading

LOCK_POLL_S = 0.02   # how often a request waiting for the plan in progress checks whether it must stop


class PlanGate:
    """The plan lock (:attr:`lock`, also the staging's: parameter sets go in force between plans) and the
    closing reason (:attr:`closing`, a string: ``""`` while requests are taken)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.closing = ""

    def close(self, reason):
        """Stop the requests in flight and refuse new ones, with ``reason`` (deactivate, shutdown)."""
        self.closing = reason

    def reopen(self):
        """Take requests again (activate)."""
        self.closing = ""

    def stopped(self, should_stop=None):
        """Whether a request must end now: the node is closing, or its own ``should_stop()`` is true."""
        return bool(self.closing) or (should_stop is not None and bool(should_stop()))

    def stop_message(self, message):
        """``message`` of a stopped request, prefixed with the closing reason while the node closes."""
        return f"aborted: {self.closing} ({message})" if self.closing else message

    def enter(self, wait, should_stop=None):
        """Take the lock; True when taken. ``wait`` false: False at once when a plan runs; ``wait`` true:
        wait for it, unless the request is :meth:`stopped` first (then False)."""
        if not wait:
            return self.lock.acquire(blocking=False)
        while not self.lock.acquire(timeout=LOCK_POLL_S):
            if self.stopped(should_stop):
                return False
        return True

    def leave(self):
        self.lock.release()

    def idle(self):
        """Whether no plan runs now."""
        if not self.lock.acquire(blocking=False):
            return False
        self.lock.release()
        return True
