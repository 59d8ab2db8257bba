"""The results harness's summary figures (services/results.py)."""

from __future__ import annotations

from services.results import censored_median, summary_table


def _runs(*hits_and_trials):
    return [{"to_threshold": h, "trials": n} for h, n in hits_and_trials]


def test_a_seed_that_never_reached_counts_as_more_than_its_trials():
    assert censored_median(_runs((54, 300), (39, 300), (71, 300))) == "54 [39-71]"
    # Dropping the censored seed would report 107 [86-128]; it counts as >200 instead.
    assert censored_median(_runs((86, 200), (None, 200), (128, 200))) == "128 [86 to >200]"
    assert censored_median(_runs((86, 200), (None, 200), (None, 250))) == ">200 [86 to >250]"
    assert censored_median(_runs((10, 50), (20, 50))) == "15 [10-20]"
    assert censored_median(_runs((10, 50), (None, 60))) == ">35 [10 to >60]"
    assert censored_median(_runs((10, 50), (None, 60), (None, 40), (5, 9))) == ">25 [5 to >60]"
    assert censored_median(_runs((None, 50), (None, 60))) == "not reached"


def test_mimo_second_level_has_the_thesis_figures():
    rows = [{"name": "rawc", "algorithm": "rawc", "to_threshold": None, "trials": 10000}]
    assert "| 10000 |" in summary_table(rows, "mimo", -0.129)[2]
    assert "| > 10000 |" in summary_table(rows, "mimo")[2]
    assert "| - |" in summary_table(rows, "mimo", -0.2)[2]
