"""``difftraj bench reachability`` on a few pairs: both verdicts per pair, the report counts them."""

from difftraj_ros.bench.reachability import bench_reachability, format_report


def test_rows_compare_the_3dof_verdict_with_the_6dof_reference():
    report = bench_reachability(n=4, seed=3)
    rows = report["rows"]
    assert len(rows) == 4 and all(r["time_s"] > 0 for r in rows)
    assert {type(r["reachable"]) for r in rows} == {type(r["reference"]) for r in rows} == {bool}
    text = format_report(report)
    agree = sum(r["reachable"] == r["reference"] for r in rows)
    assert f"agreement      {agree}/4" in text and text.count("disagree") == 4 - agree
