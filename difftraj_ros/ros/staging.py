"""Parameter sets staged, built off the caller's thread and put in force between plans (no ROS import).

The planner node's configuration staging. A validated set is *staged* at once (:meth:`Staging.stage`:
the parameter services answer then); the planner thread *builds* the newest staged one (a new planner,
warmed up, when the planner configuration or the model changed), once per burst of sets, as each build
takes whatever was staged last; a built one goes *in force* under the plan lock, between plans: a plan in
progress keeps its configuration. A plan's first step, :meth:`Staging.await_sets`, waits for the builds
of every set staged before it (not for sets that arrive while it waits), so a set answered success is in
force for the very next plan. A build that fails (out of memory, say) with nothing newer staged is
reported to ``failed(configuration in force)``, which puts the parameters back.
"""

import queue
import threading
from concurrent.futures import Future

from difftraj_ros.planning.planner import Planner


class PlannerThread:
    """The one thread every warm-up, build and plan of a node runs on, in order (SCvx caches its
    sub-problems per thread). A daemon thread, so that a build that cannot be interrupted (cvxpy compiles
    for seconds) does not hold up the end of the process: :meth:`shutdown` waits at most ``timeout_s``."""

    def __init__(self, name="planner"):
        self._calls = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(self, function, *args, **kwargs):
        """Run ``function(*args, **kwargs)`` on the thread; returns its ``concurrent.futures.Future``."""
        future = Future()
        self._calls.put((future, function, args, kwargs))
        return future

    def shutdown(self, timeout_s):
        """Run what was submitted, then end; wait for that at most ``timeout_s`` (s)."""
        self._calls.put(None)
        self._thread.join(timeout_s)

    def _run(self):
        while (call := self._calls.get()) is not None:
            future, function, args, kwargs = call
            if future.set_running_or_notify_cancel():
                try:
                    future.set_result(function(*args, **kwargs))
                except BaseException as exc:  # noqa: BLE001 -- handed to the caller through the future
                    future.set_exception(exc)


def built(configuration, base):
    """The planner for ``configuration`` (``settings``, ``config``, ``pipeline``): ``base``'s ``(configuration,
    planner)`` one if the planner configuration and the model are the same, else a new one, warmed up (a
    changed cvxpy structure compiles now, not inside a plan's deadline)."""
    if base is not None and (configuration.config, configuration.pipeline) == (base[0].config, base[0].pipeline):
        return base[1]
    planner = Planner(configuration.pipeline, configuration.config)
    planner.warm_up()
    return planner


class Staging:
    """Staged sets of one node. ``submit(fn)`` runs ``fn`` on the planner thread (a Future);
    ``in_force()`` is the ``(configuration, planner)`` in force (None: unconfigured);
    ``put_in_force(configuration, planner)`` is called under ``plan_lock``; ``failed(configuration)`` after
    a build failed with nothing newer staged; ``log(message)`` reports a failed build; ``build`` is
    :func:`built` unless given."""

    def __init__(self, submit, in_force, put_in_force, plan_lock, failed, log, build=built):
        self._submit, self._in_force, self._put_in_force = submit, in_force, put_in_force
        self._plan_lock, self._failed, self._log, self._built = plan_lock, failed, log, build
        self._lock = threading.Lock()
        self._staged = self._ready = self._build = None
        self.sets = self._sets_built = 0   # sets staged, and how many of them a build has taken
        self._stopped = False              # stop(): a build in progress puts nothing in force

    def stage(self, configuration):
        """Stage a validated ``configuration``; the planner thread builds the newest (returns at once)."""
        with self._lock:
            self.sets += 1
            self._staged = configuration, self.sets
            if self._build is None:
                self._build = self._submit(self._build_staged)

    def put_in_force_now(self, configuration):
        """Configure: build ``configuration`` on the planner thread, wait for it, and put it in force (under
        the plan lock); a build error is raised."""
        planner = self._submit(self._built, configuration, None).result()
        with self._plan_lock:
            self._put_in_force(configuration, planner)

    def await_sets(self):
        """Under the plan lock: wait for the builds of every set staged so far (a burst may need two: the
        one in progress, then the newest staged), and put the newest in force."""
        with self._lock:
            wanted = self.sets
        while True:
            with self._lock:
                build, done = self._build, self._sets_built >= wanted
            if done or build is None:
                break
            build.result()
        self.take_ready()

    def take_ready(self, lock=False):
        """Put the built configuration in force (under the plan lock: ``lock`` takes it)."""
        if lock:
            with self._plan_lock:
                return self.take_ready()
        with self._lock:
            ready, self._ready = self._ready, None
        if ready is not None and self._in_force() is not None and not self._stopped:   # not after a cleanup
            self._put_in_force(*ready)

    def clear(self):
        """Drop what is staged and built (cleanup: configure reads the parameters again)."""
        with self._lock:
            self._staged = self._ready = None

    def stop(self):
        """The node is being destroyed: a build in progress puts nothing in force."""
        with self._lock:
            self._stopped = True

    def _build_staged(self):
        """On the planner thread: build the newest staged configuration and leave it ready; sets that
        arrived during the build get one more; then it goes in force as soon as no plan runs."""
        with self._lock:
            (configuration, number), self._staged = self._staged, None
            base = self._ready or self._in_force()
        try:
            ready = configuration, self._built(configuration, base)
        except Exception as exc:  # noqa: BLE001 -- validated, so unexpected: the configuration in force stays
            ready = None
            self._log(f"parameters not applied: building the planner failed: {exc!r}")
        with self._lock:
            self._sets_built = number
            if self._stopped:
                self._build = None
                return
            self._ready = ready or self._ready
            self._build = self._submit(self._build_staged) if self._staged is not None else None
            revert = ready is None and self._staged is None and base is not None
        if revert:
            self._failed((self._ready or base)[0])
        threading.Thread(target=self.take_ready, kwargs={"lock": True}, daemon=True).start()
