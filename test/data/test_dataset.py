"""Dataset generation, resume and loading (difftraj_ros.data.dataset, difftraj_ros.data.executors)."""

import json
import shutil
import sys

import numpy as np
import pytest

from difftraj_ros.core.validation import ConfigError
from difftraj_ros.data import dataset
from difftraj_ros.data.executors import DaskExecutor
from difftraj_ros.vehicle.distribution import ProblemDistribution

SEED = 2  # its first problems converge in ~1.3 s each


def records(path):
    return [json.loads(line) for line in (path / dataset.RECORDS).read_text().splitlines()]


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """A 3-problem dataset solved by a 2-process pool, and its summary."""
    path = tmp_path_factory.mktemp("data") / "ds"
    return path, dataset.generate(path, 3, SEED, workers=2, progress=False)


@pytest.fixture
def copy(generated, tmp_path):
    """A private copy of the generated dataset, for tests that change it."""
    return shutil.copytree(generated[0], tmp_path / "ds")


def test_generate_writes_manifest_and_records(generated):
    path, summary = generated
    assert summary["n"] == summary["done"] == summary["new"] == 3
    assert summary["converged"] + summary["failed"] == 3
    manifest = json.loads((path / dataset.MANIFEST).read_text())
    assert manifest["seed"] == SEED and manifest["n"] == 3 and manifest["format_version"] == 1
    assert manifest["distribution"]["T_max"] == [3.0, 10.0]
    assert sorted(r["index"] for r in records(path)) == [0, 1, 2]

    data = dataset.load(path)
    n_conv = summary["converged"]
    assert n_conv >= 1
    assert data["trajectories"].shape == (n_conv, 20, 17)
    assert data["trajectories"].dtype == np.float64 and np.all(np.isfinite(data["trajectories"]))
    assert list(data["indices"]) == sorted(data["indices"])
    assert data["t_f"].shape == (n_conv,) and np.all(data["t_f"] > 0)
    assert len(data["params"]) == n_conv and len(data["failures"]) == summary["failed"]
    assert set(data["stats"]) == {"iterations", "solve_time_s", "thrust_to_weight"}
    assert data["manifest"]["seed"] == SEED
    np.testing.assert_array_equal(dataset.load(path / dataset.RECORDS)["trajectories"], data["trajectories"])


def test_resume_solves_only_missing_indices(tmp_path):
    path = tmp_path / "ds"
    assert dataset.generate(path, 2, SEED, workers=1, progress=False)["new"] == 2
    summary = dataset.generate(path, 4, SEED, workers=1, progress=False)
    assert summary["new"] == 2 and summary["done"] == 4
    indices = [r["index"] for r in records(path)]
    assert sorted(indices) == [0, 1, 2, 3]
    assert json.loads((path / dataset.MANIFEST).read_text())["n"] == 4
    assert dataset.generate(path, 4, SEED, workers=1, progress=False)["new"] == 0


def test_resume_rejects_a_different_seed_or_distribution(tmp_path):
    dataset.generate(tmp_path, 0, SEED, progress=False)  # a manifest, no solves
    with pytest.raises(ConfigError) as err:
        dataset.generate(tmp_path, 3, SEED + 1, workers=1, progress=False)
    assert err.value.field == "seed"
    with pytest.raises(ConfigError) as err:
        dataset.generate(tmp_path, 3, SEED, workers=1, progress=False,
                         distribution=ProblemDistribution(T_max=(3.0, 9.0)))
    assert err.value.field == "distribution.T_max"
    assert json.loads((tmp_path / dataset.MANIFEST).read_text())["n"] == 0
    assert (tmp_path / dataset.RECORDS).read_text() == ""


def test_truncated_last_line_is_skipped_on_load_and_redone_on_resume(copy):
    lines = (copy / dataset.RECORDS).read_text().splitlines()
    torn = json.loads(lines[-1])["index"]
    (copy / dataset.RECORDS).write_text("\n".join(lines[:-1]) + "\n" + lines[-1][:100])

    data = dataset.load(copy)
    assert torn not in data["indices"] and torn not in [f["index"] for f in data["failures"]]
    assert len(data["indices"]) + len(data["failures"]) == 2

    summary = dataset.generate(copy, 3, SEED, workers=1, progress=False)
    assert summary["new"] == 1 and summary["done"] == 3
    assert sorted(r["index"] for r in records(copy)) == [0, 1, 2]


def test_malformed_middle_line_is_an_error(tmp_path):
    (tmp_path / dataset.RECORDS).write_text('{"index": 0, "conv\n{"index": 1}\n')
    with pytest.raises(ConfigError, match=r"records.jsonl:1"):
        dataset.load(tmp_path)


def test_failed_samples_are_recorded_and_the_run_continues(tmp_path):
    weak = ProblemDistribution(T_max=(0.5, 0.6), T_min=(0.01, 0.1))  # thrust-to-weight < 1
    summary = dataset.generate(tmp_path / "weak", 2, 0, workers=1, progress=False, distribution=weak)
    assert summary["done"] == summary["failed"] == 2 and summary["converged"] == 0
    assert sum(summary["failures_by_reason"].values()) == 2
    assert all(":" not in reason for reason in summary["failures_by_reason"])
    for record in records(tmp_path / "weak"):
        assert not record["converged"] and record["reason"] != "converged"
        assert record["thrust_to_weight"] < 1
        assert np.array(record["trajectory"]).shape == (20, 17)  # the last iterate

    broken = ProblemDistribution(T_max=(0.5, 0.6), T_min=(0.7, 0.8))  # sampling raises
    summary = dataset.generate(tmp_path / "broken", 2, 0, workers=1, progress=False, distribution=broken)
    assert summary["failures_by_reason"] == {"error": 2}
    data = dataset.load(tmp_path / "broken")
    assert data["trajectories"].shape == (0, 20, 17)
    assert [f["index"] for f in data["failures"]] == [0, 1]
    assert data["failures"][0]["reason"].startswith("error: ConfigError: T_min")


def test_load_errors_name_the_path(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing"):
        dataset.load(tmp_path / "missing")
    with pytest.raises(ConfigError, match="records.jsonl") as err:
        dataset.load(tmp_path)
    assert err.value.field == str(tmp_path)


def test_dask_scheduler_gives_the_same_records(generated, tmp_path):
    distributed = pytest.importorskip("dask.distributed")
    path, _ = generated
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                                  dashboard_address=None) as cluster:
        summary = dataset.generate(tmp_path / "ds", 3, SEED, scheduler=cluster, progress=False)
    assert summary["done"] == 3
    local, remote = dataset.load(path), dataset.load(tmp_path / "ds")
    np.testing.assert_array_equal(local["indices"], remote["indices"])
    # Not bitwise: a process's first cvxpy solve (full canonicalization) and its later, cached
    # solves differ by ~1e-5, well inside the SCvx tolerance (tol_step = 1e-3).
    assert np.allclose(local["trajectories"], remote["trajectories"], atol=1e-4)
    assert np.allclose(local["t_f"], remote["t_f"], atol=1e-4)
    coarse = lambda data: [(f["index"], f["reason"].split(":")[0]) for f in data["failures"]]  # noqa: E731
    assert coarse(local) == coarse(remote)


def test_dask_missing_gives_install_hint(monkeypatch):
    monkeypatch.setitem(sys.modules, "dask.distributed", None)
    with pytest.raises(ImportError, match=r"pip install 'dask\[distributed\]'"):
        with DaskExecutor("tcp://127.0.0.1:1"):
            pass
