"""``difftraj bench planner`` on two plans: rows, report, the reference gap and the baseline side by side."""

import json
import math

import numpy as np
import ros_support  # noqa: F401  (discovery off before rclpy starts)

from difftraj_ros.bench.planner import bench_planner, format_report, side_by_side
from difftraj_ros.core.risk_map import RiskMap, load_risk_map, random_obstacle_field

FAST = {"candidates": 16, "max_refinements": 3, "deadline_s": 120.0}


def test_bench_rows_report_latency_and_the_gap_to_the_reference_of_accepted_plans(tmp_path):
    report = bench_planner(n=2, seed=0, out_dir=tmp_path, parameters=FAST, reference=True, baseline=True)
    rows = report["rows"]
    assert len(rows) == 2 and report["log_bytes"] > 0
    assert all(row["latency_s"] >= row["time_sampling"] + row["time_refining"] > 0 for row in rows)
    accepted = [row for row in rows if row["accepted"]]
    assert accepted, [row["message"] for row in rows]
    for row in accepted:
        assert "reference_t_f" in row and "t_f_gap_pct" in row
        if math.isfinite(row["reference_t_f"]):
            assert math.isclose(row["t_f_gap_pct"], 100.0 * (row["t_f"] / row["reference_t_f"] - 1.0))
            assert row["t_f_gap_pct"] > -50.0
    assert all("reference_t_f" not in row for row in rows if not row["accepted"])
    assert "t_f vs reference" in format_report(report)
    for row in rows:
        base = row["baseline"]
        assert base["latency_s"] >= base["plan_s"] > 0 and base["refinements"] >= 1
        if base["accepted"]:
            assert base["landing_risk"] <= 0.05 and base["stage"] in ("divert", "cold start")
    assert "side by side" in format_report(report)
    for row in rows:   # each request can be planned again from its row: the state and the map's obstacles
        path = tmp_path / f"obstacles_{row['index']}.json"
        path.write_text(json.dumps(row["obstacles"]))
        again = load_risk_map(path)
        expected = RiskMap.from_obstacles(random_obstacle_field(np.random.default_rng([0, row["index"]])))
        assert np.allclose(again.risk, expected.risk) and len(row["state"]) == 14
    summary = side_by_side(rows)
    assert summary["planner"]["n"] == summary["baseline"]["n"] == 2
