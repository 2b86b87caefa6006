"""``difftraj evaluate paper --quick``: every experiment runs on tiny settings and lands in the table."""

import json

import pytest

from difftraj_ros.studies import paper


def test_quick_paper_report_writes_table_json_and_figures(bundled_pipeline, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)          # no data/ here: the dataset experiments must be skipped
    report = paper.evaluate_paper(bundled_pipeline, tmp_path / "out", paper.QUICK, progress=False)
    out = tmp_path / "out" / "paper"
    assert json.loads((out / "report.json").read_text())["rows"] == report["rows"]
    assert set(report["skipped"]) == {"distribution", "warmstart"}
    assert set(report["experiments"]) == {name for name, _, _ in paper.EXPERIMENTS} - set(report["skipped"])
    table = (out / "report.md").read_text().splitlines()
    assert table[0] == "| paper figure | paper value | ours | command | commit |"
    body = [line for line in table[2:] if line.startswith("|")]
    assert len(body) == len(report["rows"]) >= 8
    assert all(line.count("|") == 6 and f"| {report['commit']} |" in line and "`difftraj " in line for line in body)
    assert sum("skipped" in line for line in table) == 2
    for figure in ("glideslope/glideslope_side_view.png", "risk/risk_maps.png", "energy/negative_energy.png",
                   "homotopy/homotopy_samples.png"):
        assert (out / figure).read_bytes()[:4] == b"\x89PNG"
    assert report["experiments"]["timing"]["sampling_n"] == paper.QUICK.sampling_n


def test_only_runs_the_named_experiments(bundled_pipeline, tmp_path):
    report = paper.evaluate_paper(bundled_pipeline, tmp_path, paper.QUICK, progress=False, only=["inpainting"])
    assert list(report["experiments"]) == ["inpainting"] and len(report["rows"]) == 1


@pytest.mark.slow   # 6 SCvx solves for the two datasets, 5 for the warm-start problem
def test_dataset_experiments_run_when_their_data_exists(bundled_pipeline, tmp_path, monkeypatch):
    from difftraj_ros.data import dataset
    monkeypatch.chdir(tmp_path)
    dataset.generate(tmp_path / paper.TRAIN, 2, 0, workers=1, progress=False)
    dataset.generate(tmp_path / paper.HELD_OUT, 2, 1, workers=1, progress=False)
    report = paper.evaluate_paper(bundled_pipeline, tmp_path / "out", paper.QUICK, progress=False,
                                  only=["distribution", "warmstart"])
    assert report["skipped"] == {} and set(report["experiments"]) == {"distribution", "warmstart"}
    assert [row[0] for row in report["rows"]] == ["distribution figures (per channel)", "warm-start table"]
