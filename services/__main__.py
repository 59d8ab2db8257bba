"""``python -m irl.services NAME --config FILE``: one process of a run, as the launcher starts
it (``irl service`` is the same with the run options of the command line)."""

from __future__ import annotations

import argparse

from irl.messages import SERVICES
from irl.services.process import load_run_config, run_service

ap = argparse.ArgumentParser(prog="python -m irl.services", description=__doc__)
ap.add_argument("name", choices=SERVICES)
ap.add_argument("--config", required=True, help="the run's config JSON, as the launcher writes it")
a = ap.parse_args()
run_service(a.name, load_run_config(a.config))
