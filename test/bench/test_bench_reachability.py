"""``difftraj bench reachability`` on a few pairs: a 6-DoF-feasible site is never called unreachable."""

from difftraj_ros.bench.reachability import bench_reachability, format_report


def test_rows_compare_the_3dof_verdict_with_the_6dof_reference():
    report = bench_reachability(n=4, seed=3)
    rows = report["rows"]
    assert len(rows) == 4 and all(r["time_s"] > 0 for r in rows)
    assert all(r["reachable"] for r in rows if r["reference"])   # the 3-DoF test relaxes the 6-DoF problem
    text = format_report(report)
    assert "agreement" in text and text.count("disagree") == sum(r["reachable"] != r["reference"] for r in rows)
