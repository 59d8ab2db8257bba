"""The results harness's summary figures (tools/results.py)."""

from __future__ import annotations

from irl.tools.results import censored_median, summary_table


def _runs(*hits_and_trials):
    return [{"to_threshold": h, "trials": n} for h, n in hits_and_trials]


def test_a_seed_that_never_reached_counts_as_more_than_its_trials():
    assert censored_median(_runs((54, 300), (39, 300), (71, 300))) == "54 [39-71]"
    # Dropping the censored seed would report 107 [86-128]; it counts as >200 instead.
    assert censored_median(_runs((86, 200), (None, 200), (128, 200))) == (
        "128 [86-128; not within 200]")
    assert censored_median(_runs((86, 200), (None, 200), (None, 250))) == (
        ">200 [86; not within 200, 250]")
    assert censored_median(_runs((10, 50), (20, 50))) == "15 [10-20]"
    # Two seeds, one censored at 60: the median exceeds (10 + 60) / 2.
    assert censored_median(_runs((10, 50), (None, 60))) == ">35 [10; not within 60]"
    assert censored_median(_runs((10, 50), (None, 60), (None, 40), (5, 9))) == (
        ">25 [5-10; not within 60, 40]")
    assert censored_median(_runs((None, 50), (None, 60))) == "not reached"


def test_mimo_second_level_has_the_thesis_figures():
    rows = [{"name": "rawc", "algorithm": "rawc", "to_threshold": None, "trials": 10000}]
    assert "| 10000 |" in summary_table(rows, "mimo", -0.129)[2]
    assert "| > 10000 |" in summary_table(rows, "mimo")[2]
    assert "| - |" in summary_table(rows, "mimo", -0.2)[2]


def test_report_tables_and_plot_from_run_files(tmp_path):
    import json

    from irl.tools.profiles import build_config
    from irl.tools.results import report

    paths = []
    for seed, n in ((1, 40), (2, 60)):
        # minibatch and initial weights at the defaults, so that the rows carry no tag (the
        # profile's minibatch 32 and N(0, 1) would)
        cfg = build_config("mimo-irawc", {"seed": seed, "algorithm.minibatch": 1,
                                          "algorithm.hidden_init_variance": "1/d"}).model_dump(
            mode="json")
        # Reward per step rises from -1 to 0 over the run: the -0.115 level comes at a known trial.
        rows = [[200, -200 * (1 - k / n), False, float(k), [0.0] * 5] for k in range(n)]
        path = tmp_path / f"m{seed}.json"
        path.write_text(json.dumps({"config": cfg, "columns": ["steps", "total_reward",
                                    "terminal", "wall_s", "x0"], "trials": rows}))
        paths.append(str(path))
    text = report(paths, str(tmp_path / "c.png"), window=5)
    # Trials k-9..k (from 0) average -(1 - (k - 4.5) / n) per step: -0.115 first at
    # k >= 0.885 n + 4.5, so never within seed 1's 40 trials and after 59 trials of seed 2's 60.
    per_run = [line.split("|") for line in text.splitlines() if line.startswith("| irawc |")][:2]
    assert [(c[2].strip(), c[3].strip(), c[4].strip()) for c in per_run] == [
        ("1", "40", "-"), ("2", "60", "59")]
    # The summary: seed 1's 40 trials bound the median from below, (59 + 40) / 2.
    assert "| irawc | 2 | >49 [59; not within 40] | 1/2 |" in text
    assert (tmp_path / "c.png").stat().st_size > 10_000


def test_runs_of_one_algorithm_with_different_variances_are_told_apart(tmp_path):
    import json

    from irl.tools.profiles import build_config
    from irl.tools.results import report

    paths = []
    for seed, var in ((1, 0.003), (2, 0.003), (3, 0.001)):
        cfg = build_config("mimo-irawc", {"seed": seed, "distribution.variance": var,
                                          "algorithm.minibatch": 1,  # no minibatch tag,
                                          "algorithm.hidden_init_variance": "1/d"})  # nor this
        rows = [[200, -100.0, False, 1.0, [0.0] * 5]] * 12
        path = tmp_path / f"v{seed}.json"
        path.write_text(json.dumps({"config": cfg.model_dump(mode="json"), "columns": [
            "steps", "total_reward", "terminal", "wall_s", "x0"], "trials": rows}))
        paths.append(str(path))
    text = report(paths, None)
    assert "| irawc (variance 0.003) | 2 | not reached |" in text
    assert "| irawc (variance 0.001) | 1 | not reached |" in text
    assert "(variance" not in report(paths[:2], None)  # one variance: no tag


def test_the_trials_after_the_threshold_are_summed_up_per_algorithm():
    """A sweep's ``stop.after_average``: the N trials after each run's own threshold, median
    [range] over the seeds that reached it (the others have no such trials)."""
    from irl.tools.results import after_table, run_row

    def run(seed, rewards, terminal, after):
        return {"config": {"algorithm": {"name": "irawc"}, "seed": seed, "plant": {},
                           "stop": {"after_average": after}},
                "total_reward": rewards, "steps": [10] * len(rewards), "terminal": terminal}

    # Seed 1 reaches 0.75 (10 trials of 7.5 per 10 steps) at trial 10, then 4 trials: two hit.
    a = run(1, [7.5] * 10 + [5.0, 10.0, -10.0, 10.0], [False] * 12 + [True, True], 4)
    b = run(2, [0.0] * 2 + [7.5] * 10 + [10.0] * 4, [False] * 16, 4)  # at 12; none hit
    c = run(3, [0.0] * 14, [False] * 14, 4)  # never: no after trials
    rows = []
    for r in (a, b, c):
        row = run_row(r, 0.75)
        row["name"] = "irawc"
        rows.append(row)
    assert rows[0]["to_threshold"] == 10 and rows[0]["after_average"] == (5 + 10 - 10 + 10) / 40
    assert rows[0]["after_bound_fraction"] == 0.5 and "after_average" not in rows[2]
    table = after_table(rows, 0.75)
    assert table[0].startswith("| algorithm | seeds | trials to 0.75")
    assert "the 4 trials after" in table[0]
    assert table[2] == ("| irawc | 2 | 11 [10-12] | 0.00 [0.00-0.00] | 0.688 [0.375-1.000] | "
                        "25.0% [0.0%-50.0%] |")
    assert after_table(rows[2:], 0.75) == []


def test_the_variance_scan_chooses_by_seeds_reached_then_median():
    """The rule of docs/results.md: most seeds reaching the threshold, then the lower median
    (a seed that did not reach it beyond any that did), over the seeds every variance ran;
    a tie left keeps the profiles' variance."""
    from irl.tools.results import variance_choice

    def rows(member, variance, hits):
        return [{"member": member, "variance": variance, "seed": s, "to_threshold": h}
                for s, h in enumerate(hits, 1)]

    scan = (rows("a", 10.0, [None, None, 474]) + rows("a", 25.0, [237, 233, None])
            + rows("a", 50.0, [209, 276, 224]) + rows("a", 100.0, [243, 154]))  # seed 3 missing
    scan += rows("b", 25.0, [300, None, None]) + rows("b", 50.0, [100, None, None])
    scan += rows("c", 25.0, [None, None]) + rows("c", 50.0, [None, None])  # a tie: keep 25
    scan += rows("d", 50.0, [400, 500]) + rows("d", 100.0, [500, 400])  # a tie without 25
    scan += rows("e", 25.0, [1, 2])  # one variance: no choice to make
    table = variance_choice(scan, keep=25.0)
    assert table[2] == ("| a | 1, 2 | 10: 0/2, - | 25: 2/2, 235 | 50: 2/2, 242.5 | "
                        "100: 2/2, 198.5 | **100** |")  # seeds 1 and 2 only
    # 1 of 3 each, both medians beyond the cap: a tie, so 25 stays (though 50's one was faster)
    assert table[3] == "| b | 1, 2, 3 | 25: 1/3, - | 50: 1/3, - | **25** |"
    assert table[4].endswith("| **25** |") and table[5].endswith("| **50** |")
    assert len(table) == 6
    assert variance_choice(rows("e", 25.0, [1, 2])) == []
