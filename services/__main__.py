"""``python -m irl.services NAME --config FILE``: one process of a run, as the launcher starts
it (``irl service`` is the same with the run options of the command line).

With ``IRL_PROFILE=DIR`` in the environment the process runs under cProfile and leaves
``DIR/NAME.prof`` (read it with ``python -m pstats``): where a process's time goes, measured in
the run itself (docs/benchmarks.md uses it for the control path's breakdown)."""

from __future__ import annotations

import argparse
import os

from irl.messages import SERVICES
from irl.services.process import load_run_config, run_service


def main(name: str, config_path: str) -> None:
    """Run service ``name`` of the run whose config JSON is at ``config_path`` (also what the
    launcher's starter runs in a forked child: services/starter.py)."""
    cfg = load_run_config(config_path)
    if profile_dir := os.environ.get("IRL_PROFILE"):
        import cProfile

        os.makedirs(profile_dir, exist_ok=True)
        with cProfile.Profile() as prof:
            try:
                run_service(name, cfg)
            finally:
                prof.dump_stats(os.path.join(profile_dir, f"{name}.prof"))
    else:
        run_service(name, cfg)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(prog="python -m irl.services", description=__doc__)
    ap.add_argument("name", choices=SERVICES)
    ap.add_argument("--config", required=True,
                    help="the run's config JSON, as the launcher writes it")
    a = ap.parse_args()
    main(a.name, a.config)
