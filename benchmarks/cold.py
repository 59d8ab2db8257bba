"""What our Python of one exchange costs warm and after sleeping a control period.

    python -m benchmarks.cold [--n 300] [--pause 0.1]

The services' Python of a state and its action, piece by piece, in this one process (no Zenoh,
no other process): the plant's ``PlantState`` built and dumped to JSON, a topic check
(``topic_of``), the explorer's validation of that JSON, its ``Action`` built and dumped, the
plant's validation of the action. Timed back to back (warm) and after sleeping ``--pause``
seconds before each exchange, as a realtime control process sleeps between states. A tiny
pure-Python loop of the same warm cost is timed the same way, to tell what waking up costs any
code from what it costs code with a large footprint (pydantic-core's validators and
serialisers, its JSON parser), whose instructions and data the host evicts from the caches
while we sleep. Printed: p50 and p99 in microseconds per piece.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from irl.messages import Action, PlantState, key, topic_of

X = [0.1234567890123, -0.9876543210987, 3.14159265358979, 0.5]  # a cart-pole state's width
PIECES = ["state built", "state dumped", "topic_of", "state validated", "action built+dumped",
          "action validated"]


def exchange() -> list[float]:
    """The pieces' durations (s) of one exchange."""
    t = [time.perf_counter()]
    m = PlantState(run_id="r", seq=1, plant_time=0.1, wall_time=time.time(), step=1, trial=0,
                   trial_step=1, x=X, reward=0.5, deadline_misses=0)
    t.append(time.perf_counter())
    p = m.model_dump_json().encode()
    t.append(time.perf_counter())
    topic_of(key("r", "plant/state"))
    t.append(time.perf_counter())
    s = PlantState.model_validate_json(p)
    t.append(time.perf_counter())
    a = Action(run_id="r", seq=1, plant_time=s.plant_time, wall_time=time.time(), step=s.step,
               u=[0.0], theta=[0.0], logphi=-1.6, weights_version=3).model_dump_json().encode()
    t.append(time.perf_counter())
    Action.model_validate_json(a)
    t.append(time.perf_counter())
    return list(np.diff(t))


def loop(n: int = 300) -> list[float]:
    """Three calls of a small pure-Python loop (about as long warm as the exchange)."""
    out = []
    for _ in range(3):
        t0 = time.perf_counter()
        s = 0
        for i in range(n):
            s += i
        out.append(time.perf_counter() - t0)
    return out


def timed(f, n: int, pause: float) -> np.ndarray:
    rows = []
    for _ in range(n + 20):
        if pause:
            time.sleep(pause)
        rows.append(f())
    return np.array(rows[20:]) * 1e6  # the first ones: imports, first calls


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=300)
    ap.add_argument("--pause", type=float, default=0.1)
    a = ap.parse_args()
    print(f"microseconds, p50 / p99 of {a.n}; warm: back to back; asleep: {a.pause:g} s "
          "before each")
    print(f"| piece | warm | asleep {a.pause:g} s before |")
    print("|---|---|---|")
    for f, names in ((exchange, PIECES), (loop, ["loop, 1st call", "2nd", "3rd"])):
        warm, cold = timed(f, a.n, 0.0), timed(f, a.n, a.pause)
        for j, name in enumerate(names):
            print(f"| {name} | {np.median(warm[:, j]):.1f} / {np.percentile(warm[:, j], 99):.1f}"
                  f" | {np.median(cold[:, j]):.1f} / {np.percentile(cold[:, j], 99):.1f} |")
        ws, cs = warm.sum(1), cold.sum(1)
        print(f"| **all of it** | {np.median(ws):.1f} / {np.percentile(ws, 99):.1f} | "
              f"**{np.median(cs):.1f} / {np.percentile(cs, 99):.1f}** |")


if __name__ == "__main__":
    main()
