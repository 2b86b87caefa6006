"""Dataset generation: SCvx solutions of problems drawn from the Table 2 distribution.

Problem ``i`` of a dataset with seed ``s`` is drawn with ``problem_rng(s, i)``, so it does not
depend on which worker solves it or in which order: a dataset can be generated in pieces,
resumed after a crash and extended to a larger ``n``.

On-disk format (a folder)::

    DATASET/
      manifest.json    one JSON object:
                         format_version  1
                         seed            the stream seed (int)
                         n               number of problems requested (indices 0 .. n-1)
                         distribution    the ProblemDistribution fields (ranges as [lo, hi])
                         settings        the ScvxSettings fields
                         solver          {"version": scvx.solver.SOLVER_VERSION, "clarabel": its version}
                         created         UTC creation time, ISO 8601
      records.jsonl    one JSON object per finished solve, in completion order (not index
                       order), appended and flushed as each solve finishes:
                         index, seed           which problem of the stream
                         problem               Problem.to_dict() (null if sampling failed)
                         thrust_to_weight      T_max / (m_wet |g|) (null if sampling failed)
                         converged             true / false
                         reason                "converged", or why not, e.g. "iteration limit
                                               reached", "infeasible: virtual control 7.1 did
                                               not vanish", "error: <ExceptionType>: <message>"
                         iterations            SCvx iterations (0 on error)
                         t_f                   final time (null on error)
                         trajectory            K x 17 nested list in the layout of
                                               difftraj_ros.core.layout; for a failure the last
                                               iterate (null on error)
                         solve_time_s, time_discretize_s, time_solve_s   wall-clock seconds

A free-site dataset (``generate(..., free_site=FreeSiteSettings())``, ``difftraj dataset --free-site``)
has ``"mode": "free-site"`` and ``"free_site"`` (the :class:`~difftraj_ros.data.free_site.FreeSiteSettings`
fields) in its manifest (a fixed-site one ``"mode": "fixed-site"``); its records are the divert's (the
landing site free, ``problem.landing_site`` null) plus ``tails`` and ``near_sites``, lists of sub-records
(``problem``, ``converged``, ``reason``, ``iterations``, ``t_f``, ``trajectory``, ``solve_time_s``; a tail
also ``elapsed``, a near site ``offset``): :mod:`~difftraj_ros.data.free_site`.

Failed solves are records too (``converged`` false), so a resumed run does not retry them.
A run killed mid-write leaves at most a torn last line; readers skip it and a resumed run
removes it. One folder must not be written by two runs at once.
"""

import dataclasses
import json
import os
import time
from collections import Counter
from datetime import datetime, timezone
from functools import partial
from pathlib import Path

import numpy as np
from tqdm import tqdm

from difftraj_ros.core import layout as L
from difftraj_ros.core.validation import ConfigError, as_int, read_mapping
from difftraj_ros.data.executors import DaskExecutor, LocalExecutor
from difftraj_ros.data.free_site import solve_free_site_index, training_solves
from difftraj_ros.scvx.solver import ScvxSettings, solve, solver_version
from difftraj_ros.vehicle.distribution import ProblemDistribution, problem_rng
from difftraj_ros.vehicle.problem import Problem

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
RECORDS = "records.jsonl"

def solve_index(seed, index, distribution, settings):
    """Sample problem ``index`` of stream ``seed``, solve it and return its record (see above).

    Never raises for a bad sample: an exception becomes a failed record with reason
    ``"error: <ExceptionType>: <message>"``.
    """
    record = {"index": int(index), "seed": int(seed), "problem": None, "thrust_to_weight": None}
    start = time.perf_counter()
    try:
        problem = distribution.sample(problem_rng(seed, index))
        record.update(problem=problem.to_dict(), thrust_to_weight=problem.thrust_to_weight)
        solution = solve(problem, settings=settings)
    except Exception as exc:  # noqa: BLE001 — one bad sample must not stop the run
        record.update(converged=False, reason=f"error: {type(exc).__name__}: {exc}", iterations=0,
                      t_f=None, trajectory=None, solve_time_s=time.perf_counter() - start,
                      time_discretize_s=0.0, time_solve_s=0.0)
        return record
    record.update(converged=bool(solution.converged), reason=solution.reason,
                  iterations=int(solution.iterations), t_f=float(solution.t_f),
                  trajectory=solution.trajectory.tolist(), solve_time_s=solution.solve_time_s,
                  time_discretize_s=solution.time_discretize_s, time_solve_s=solution.time_solve_s)
    return record


def generate(path, n, seed, workers=None, scheduler=None, distribution=None, settings=None,
             progress=True, free_site=None):
    """Solve problems ``0 .. n-1`` of stream ``seed`` into the dataset folder ``path``; with
    ``free_site`` (a :class:`~difftraj_ros.data.free_site.FreeSiteSettings`) free-site records.

    An existing dataset at ``path`` is resumed: only indices without a record are solved, and
    ``n`` may grow. Its seed, distribution and settings must match (``ConfigError`` naming the
    field otherwise). ``workers`` processes run locally (default: all cores; 1 runs
    in-process), or ``scheduler``, a Dask scheduler address, runs the solves on that cluster.

    Returns ``{"n", "done", "converged", "failed", "failures_by_reason", "new", "wall_s"}``
    over indices ``0 .. n-1``; ``new`` counts the solves of this call, ``failures_by_reason``
    the failures by coarse reason (the text before the first ``:``).
    """
    start = time.perf_counter()
    as_int("n", n, 0)
    if workers is not None and scheduler is not None:
        raise ConfigError("workers", "give either local workers or a Dask scheduler, not both")
    path, n, seed = Path(path), int(n), int(seed)
    distribution = distribution or ProblemDistribution()
    settings = settings or ScvxSettings()
    _open_manifest(path, n, seed, distribution, settings, free_site)
    records_path = path / RECORDS
    # (converged, reason) by index; of duplicate records (two runs) the first counts, as in load
    outcomes = {r["index"]: (r["converged"], r["reason"]) for r in reversed(_resume_records(records_path))}
    todo = [i for i in range(n) if i not in outcomes]
    if free_site is None:
        task = partial(solve_index, seed, distribution=distribution, settings=settings)
    else:
        task = partial(solve_free_site_index, seed, distribution=distribution, settings=settings,
                       free_site=free_site)
    executor = DaskExecutor(scheduler) if scheduler is not None else LocalExecutor(workers)
    converged = sum(outcomes[i][0] for i in range(n) if i in outcomes)
    with open(records_path, "a") as out, executor, \
            tqdm(total=n, initial=n - len(todo), disable=not progress, unit="solve") as bar:
        bar.set_postfix(converged=converged, failed=n - len(todo) - converged)
        for record in executor.map_unordered(task, todo):
            out.write(json.dumps(record) + "\n")
            out.flush()
            outcomes[record["index"]] = (record["converged"], record["reason"])
            converged += record["converged"]
            bar.set_postfix(converged=converged, failed=bar.n + 1 - converged, refresh=False)
            bar.update()
    done = [outcomes[i] for i in range(n) if i in outcomes]
    failures = Counter(_coarse(reason) for ok, reason in done if not ok)
    return {"n": n, "done": len(done), "converged": converged, "failed": len(done) - converged,
            "failures_by_reason": dict(failures.most_common()), "new": len(todo),
            "wall_s": time.perf_counter() - start}


def load(path):
    """Read a dataset folder (or its ``records.jsonl``) into arrays.

    Returns a dict:

    - ``trajectories``: ``(N, K, 17)`` float64, the N converged records ordered by index
    - ``t_f``, ``indices``: ``(N,)``
    - ``params``: the N problem dicts (``Problem.from_dict`` rebuilds them)
    - ``stats``: ``{"iterations", "solve_time_s", "thrust_to_weight"}``, ``(N,)`` arrays
    - ``failures``: ``[{"index", "reason", "problem"}]`` ordered by index
    - ``manifest``: the manifest dict (None if only a records file without one is given)
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no dataset at {path}")
    folder, records_path = (path, path / RECORDS) if path.is_dir() else (path.parent, path)
    if not records_path.is_file():
        raise ConfigError(str(path), f"not a dataset: no {RECORDS} (written by generate)")
    manifest_path = folder / MANIFEST
    manifest = read_mapping(manifest_path) if manifest_path.is_file() else None
    records = _records_by_index(records_path)
    ok = [r for r in records if r["converged"]]
    K = len(ok[0]["trajectory"]) if ok else Problem.K

    def column(key, dtype=float):
        return np.array([r[key] for r in ok], dtype=dtype)

    return {
        "trajectories": np.array([r["trajectory"] for r in ok], dtype=float).reshape(len(ok), K, L.CHANNELS),
        "t_f": column("t_f"),
        "indices": column("index", int),
        "params": [r["problem"] for r in ok],
        "stats": {"iterations": column("iterations", int), "solve_time_s": column("solve_time_s"),
                  "thrust_to_weight": column("thrust_to_weight")},
        "failures": [{"index": r["index"], "reason": r["reason"], "problem": r["problem"]}
                     for r in records if not r["converged"]],
        "manifest": manifest,
    }


def load_free_site(path, near_sites_hidden=True):
    """The training solves of a free-site dataset folder: ``[(problem dict, trajectory (K, 17), site_given)]``
    (:func:`~difftraj_ros.data.free_site.training_solves`, records in index order)."""
    path = Path(path)
    if not is_free_site(path):
        raise ConfigError(str(path), "not a free-site dataset (difftraj dataset --free-site)")
    return training_solves(_records_by_index(path / RECORDS), near_sites_hidden)


def is_free_site(path):
    """Whether ``path`` is a free-site dataset folder (its manifest says so)."""
    manifest_path = Path(path) / MANIFEST
    return manifest_path.is_file() and read_mapping(manifest_path).get("mode") == "free-site"


def dataset_seed(path):
    """The problem stream seed in a dataset folder's manifest; None for a bare array or without a manifest."""
    manifest = Path(path) / MANIFEST
    return read_mapping(manifest).get("seed") if manifest.is_file() else None


def _coarse(reason):
    """``"infeasible: virtual control 0.12 did not vanish"`` -> ``"infeasible"``."""
    return reason.split(":", 1)[0].strip()


def _as_json(value):
    """``value`` as it reads back from JSON (tuples become lists)."""
    return json.loads(json.dumps(value))


def _open_manifest(path, n, seed, distribution, settings, free_site=None):
    """Create ``path/manifest.json``, or check an existing one against this run and grow its n."""
    if path.exists() and not path.is_dir():
        raise ConfigError(str(path), "exists and is not a dataset folder")
    manifest_path = path / MANIFEST
    wanted = {"distribution": _as_json(dataclasses.asdict(distribution)),
              "settings": _as_json(dataclasses.asdict(settings)),
              "solver": solver_version(),
              "free_site": _as_json(dataclasses.asdict(free_site)) if free_site is not None else {}}
    if manifest_path.is_file():
        manifest = read_mapping(manifest_path)
        if manifest.get("format_version") != FORMAT_VERSION:
            raise ConfigError(str(manifest_path), f"format_version {manifest.get('format_version')!r}, "
                                                  f"this version reads {FORMAT_VERSION}")
        if manifest.get("mode", "fixed-site") != _mode(free_site):
            raise ConfigError("mode", f"the dataset at {path} is {manifest.get('mode', 'fixed-site')}, this run "
                                      f"{_mode(free_site)}; use a new folder")
        if manifest.get("seed") != seed:
            raise ConfigError("seed", f"the dataset at {path} has seed {manifest.get('seed')}, got {seed}; "
                                      "resume with its seed or use a new folder")
        for group, new in wanted.items():
            old = manifest.get(group, {})
            for key in sorted(set(old) | set(new)):
                if old.get(key) != new.get(key):
                    raise ConfigError(f"{group}.{key}", f"the dataset at {path} has {old.get(key)!r}, "
                                                        f"got {new.get(key)!r}; use a new folder")
        if n <= manifest["n"]:
            return
        manifest["n"] = n
    elif (path / RECORDS).exists():
        raise ConfigError(str(path), f"has {RECORDS} but no {MANIFEST}; cannot resume it")
    else:
        manifest = {"format_version": FORMAT_VERSION, "mode": _mode(free_site), "seed": seed, "n": n, **wanted,
                    "created": datetime.now(timezone.utc).isoformat(timespec="seconds")}
    path.mkdir(parents=True, exist_ok=True)
    tmp = manifest_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(manifest, indent=2) + "\n")
    os.replace(tmp, manifest_path)  # atomic: a crash never leaves a half-written manifest


def _records_by_index(path):
    """The records of a ``records.jsonl`` in index order; of a duplicate (two runs) the first counts."""
    by_index = {}
    for record in _read_records(path)[0]:
        by_index.setdefault(record["index"], record)
    return [by_index[i] for i in sorted(by_index)]


def _mode(free_site):
    return "fixed-site" if free_site is None else "free-site"


def _read_records(path):
    """The records of a ``records.jsonl`` in file order, and the byte length of its intact part.

    Only the last line may be torn (a run killed mid-write); it is skipped. Any other
    malformed line is a ``ConfigError`` naming it.
    """
    data = path.read_bytes()
    lines = data.split(b"\n")
    records, intact = [], 0
    for lineno, line in enumerate(lines, 1):
        try:
            record = json.loads(line) if line.strip() else None
            if record is not None and not (isinstance(record, dict) and "index" in record):
                raise ValueError("not a record object")
        except ValueError as exc:  # JSONDecodeError, UnicodeDecodeError
            if lineno == len(lines):
                break
            raise ConfigError(f"{path}:{lineno}", f"malformed record ({exc})") from exc
        if record is not None:
            records.append(record)
        intact += len(line) + 1
    return records, min(intact, len(data))


def _resume_records(path):
    """The records of ``path`` (created if missing), with a torn last line cut off so that new
    records can be appended."""
    path.touch()
    records, intact = _read_records(path)
    with open(path, "r+b") as f:
        f.truncate(intact)
        if intact:
            f.seek(intact - 1)
            if f.read(1) != b"\n":  # a complete last record whose newline was lost
                f.write(b"\n")
    return records


def load_training_trajectories(path):
    """Converged ``(N, K, 17)`` trajectories of a dataset folder, or of a ``.npy`` array file."""
    path = Path(path)
    if path.suffix == ".npy":
        data = np.load(path)
    else:
        data = load(path)["trajectories"]
    if data.ndim != 3 or data.shape[0] < 2:
        raise ConfigError(str(path), f"expected an (N >= 2, K, C) trajectory array, got shape {data.shape}")
    if not np.all(np.isfinite(data)):
        raise ConfigError(str(path), "trajectories contain non-finite values")
    return data
