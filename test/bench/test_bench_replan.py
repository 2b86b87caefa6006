"""``difftraj bench replan`` and ``difftraj bench warm-start`` on a few requests: rows, summaries, reports."""

import math

from difftraj_ros.bench import replan, warm_start


def test_bench_replan_replans_from_the_previous_plan_and_fresh(bundled_pipeline):
    report = replan.bench_replan(n=2, seed=1, parameters={"deadline_s": 120.0}, pipeline=bundled_pipeline)
    replanned = [r for r in report["rows"] if "previous" in r]
    assert replanned, [r["first"]["message"] for r in report["rows"]]
    for row in replanned:
        assert 0.1 <= row["elapsed_fraction"] <= 0.3
        assert row["previous"]["replan"].startswith("from the previous plan") and row["fresh"]["replan"] == ""
        # from the previous plan: the composition's samples started at it, or the divert's solve of its rest
        assert row["previous"]["accepted"] and row["previous"]["stage"] in ("candidate", "replan"), \
            row["previous"]["message"]
        assert row["previous"]["iterations"] >= 1 and row["fresh"]["iterations"] >= 1
    s = replan.summary(report)
    assert s["previous"]["from_previous"] == len(replanned) and s["fresh"]["from_previous"] == 0
    assert s["previous"]["stage_replan"] <= len(replanned) and s["fresh"]["stage_replan"] == 0
    assert "t_f previous / fresh" in replan.format_report(report)


def test_bench_warm_start_compares_numpy_guesses_with_cold_solves():
    report = warm_start.bench_solves(n=2, steps=(3,), samples=4)
    s = warm_start.summary(report)
    assert set(s) == {"cold", "steps_3", "steps_3+fallback"} and s["cold"]["n"] == 2
    assert s["steps_3+fallback"]["converged"] >= s["cold"]["converged"]
    assert s["steps_3"]["guess_s_median"] > 0.0 and math.isfinite(s["steps_3"]["iterations_median"])
    assert "command wall" in warm_start.format_report(report, {"cold": [1.0], "warm": [1.2]})
