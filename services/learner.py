"""Learner process: holds the database, runs the internal loop, publishes the actor's weights.

``lockstep``: for each transition, the whole intensity of Table 7.2 step 4 runs, then the
weights (version = transitions processed) and statistics go out.
``realtime``: the internal loop runs in minibatch chunks as fast as the CPU allows, up to the
step's intensity; a transition arriving mid-work first publishes the weights reached so far,
and the unfinished remainder is dropped (it would otherwise pile up without bound).

Nothing is lost to a crash: each transition goes into the learner's store
(``services/store.py``) before it is learned, and the whole algorithm is checkpointed every
``persist.checkpoint_every`` transitions / ``persist.checkpoint_period_s`` seconds. A learner
that finds its store on disk is a restart: it loads the checkpoint, learns the store's later
transitions again (lockstep: with their whole intensity, so the run stays bit-identical), takes
from the run's MCAP those it never received (its subscriber is up before it reads the file),
and carries on, weights versions and sequence numbers continuing. A gap in the transitions'
``seq`` later on is filled from the MCAP too. ``persist.resume`` starts a fresh run from a
recording's database and last weights (``services/offline.py``).
"""

from __future__ import annotations

import os
import time

from irl.core.algorithms import Transition, make_algorithm
from irl.core.config import RunConfig
from irl.core.runner import build_plant
from irl.core.seeding import derive_seeds
from irl.core.transitions import TransitionBuilder
from irl.messages import TransitionMsg
from irl.services.bus import Bus
from irl.services.recorder import FLUSH_PERIOD_S
from irl.services.runtime import StopFlag, setup_logging
from irl.services.store import LearnerStore, run_files


def run(cfg: RunConfig) -> None:
    log = setup_logging("learner")
    stop = StopFlag()
    import torch

    torch.set_num_threads(1)  # one core for learning, the other for control
    if cfg.clock == "realtime":
        os.nice(10)  # control deadlines come first
    bus = Bus(cfg, "learner")
    inbox = bus.subscribe("explorer/transition")
    bus.serve_latest("learner/weights")  # a (re)started explorer asks for the newest weights
    bus.declare_alive()
    try:
        if bus.wait_alive(["recorder"], timeout=60, stop=stop):
            _loop(cfg, bus, inbox, stop, log)
    finally:
        bus.close()


def _loop(cfg: RunConfig, bus: Bus, inbox, stop: StopFlag, log) -> None:
    store = LearnerStore(cfg)
    try:
        _learn(cfg, bus, inbox, stop, log, store)
    finally:
        store.close()


def _mcap_transitions(cfg: RunConfig, seqs: dict[str, int] | None = None) -> list[TransitionMsg]:
    """The run's recorded transitions in file order (every segment, unfinished ones too);
    ``seqs`` collects the learner's own last recorded sequence numbers."""
    from irl.services.recordings import iter_messages

    out = []
    for path in run_files(cfg):
        for suffix, m in iter_messages(path, {"explorer/transition", "learner/weights",
                                              "learner/stats"}):
            if m.run_id != cfg.run_id:
                continue
            if suffix == "explorer/transition":
                out.append(m)
            elif seqs is not None:
                seqs[suffix] = max(seqs.get(suffix, 0), m.seq + 1)
    return out


def _restore(cfg: RunConfig, bus: Bus, store: LearnerStore, log):
    """The algorithm as the run left it: the checkpoint, then the store's later transitions,
    then (after a restart) the run's MCAP for those the learner never received."""
    plant = build_plant(cfg)
    build = TransitionBuilder(cfg, plant)
    ck = store.load_checkpoint()
    if ck is not None:
        algo, base, covered = ck["algo"], ck["version_base"], ck["lines"]
        bus._seq.update(ck["seqs"])
    elif cfg.persist.resume:
        from irl.services.restore import resume_algorithm

        algo = resume_algorithm(cfg.persist.resume, cfg)
        base, covered = algo.n_observed, 0
        store.checkpoint(algo, base, bus._seq)  # a restart finds the resumed database here
        log.info("resumed from %s: %d transitions, weights of its learner",
                 cfg.persist.resume, algo.n_observed)
    else:
        algo = make_algorithm(cfg, plant, derive_seeds(cfg.seed)["learner"])
        base, covered = 0, 0
    todo = list(store.transitions[covered:])
    steps = {m.step for m in store.transitions}
    if store.restarted:
        # Everything published before our subscriber was declared reaches the MCAP within a
        # flush period or two; what came after is in the inbox. Read the file after both.
        time.sleep(2 * FLUSH_PERIOD_S + 0.3)
        seqs: dict[str, int] = {}
        missed = [m for m in _mcap_transitions(cfg, seqs) if m.step not in steps]
        for suffix, n in seqs.items():
            bus._seq[suffix] = max(bus._seq[suffix], n)
        missed = list({m.step: m for m in missed}.values())
        missed.sort(key=lambda m: m.step)
        for m in missed:
            store.append(m.model_dump_json().encode())
            steps.add(m.step)
        todo += missed
        log.info("restart: checkpoint at %d transitions, %d more from the store, %d from the "
                 "recording", algo.n_observed, len(todo) - len(missed), len(missed))
    lockstep = cfg.clock == "lockstep"
    for m in todo:  # lockstep: the whole intensity again, exactly as the first time
        tr = build.transition(m)
        if tr is not None:
            owed = algo.observe(tr)
            if lockstep:  # realtime drops a superseded step's work anyway
                algo.update(owed)
    last_seq = max((m.seq for m in [*store.transitions, *todo]), default=-1)
    return algo, base, steps, last_seq


def _fill_gap(cfg: RunConfig, steps: set[int], lo: int, hi: int, log) -> list[TransitionMsg]:
    """Transitions with seq in [lo, hi) that did not arrive: from the MCAP, once it has them
    (the recorder flushes every FLUSH_PERIOD_S); gives up after a few seconds."""
    deadline = time.monotonic() + 6 * FLUSH_PERIOD_S + 1.0
    while True:
        got = {m.seq: m for m in _mcap_transitions(cfg)
               if lo <= m.seq < hi and m.step not in steps}
        if len(got) == hi - lo or time.monotonic() > deadline:
            break
        time.sleep(FLUSH_PERIOD_S / 2)
    if len(got) < hi - lo:
        log.warning("transitions seq %d..%d: %d not found in the recording", lo, hi - 1,
                    hi - lo - len(got))
    elif got:
        log.info("backfilled %d transitions from the recording", len(got))
    return sorted(got.values(), key=lambda m: m.seq)


def _learn(cfg: RunConfig, bus: Bus, inbox, stop: StopFlag, log, store: LearnerStore) -> None:
    algo, base, steps, last_seq = _restore(cfg, bus, store, log)
    build = TransitionBuilder(cfg, algo.plant)
    lockstep = cfg.clock == "lockstep"
    chunk = cfg.algorithm.minibatch
    plant_time, owed, done = 0.0, 0, 0
    t_rate, n_rate, rate = time.monotonic(), 0, 0.0
    last_ck_n, last_ck_t = algo.n_observed, time.monotonic()

    def publish() -> None:
        nonlocal t_rate, n_rate, rate
        bus.publish("learner/weights", plant_time, version=algo.n_observed - base,
                    algorithm=algo.name, n_params=algo.actor.n_params,
                    weights=algo.actor.get_flat().tolist())
        now = time.monotonic()
        if now - t_rate > 1.0:
            rate = (algo.total_updates - n_rate) / (now - t_rate)
            t_rate, n_rate = now, algo.total_updates
        st = algo.step_stats
        k = max(st.updates, 1)
        db = getattr(algo, "db", None)
        bus.publish("learner/stats", plant_time, version=algo.n_observed - base,
                    db_size=len(db) if db is not None else 0, updates=done, owed=owed_step,
                    total_updates=algo.total_updates, mean_abs_td=st.sum_abs_td / k,
                    mean_rho=st.sum_rho / k, updates_per_s=rate)

    def maybe_checkpoint(force: bool = False) -> None:
        nonlocal last_ck_n, last_ck_t
        p = cfg.persist
        if algo.n_observed == last_ck_n and not force:
            return
        if force or algo.n_observed - last_ck_n >= p.checkpoint_every or \
                time.monotonic() - last_ck_t >= p.checkpoint_period_s:
            store.checkpoint(algo, base, bus._seq)
            last_ck_n, last_ck_t = algo.n_observed, time.monotonic()

    def take(m: TransitionMsg) -> Transition | None:
        """Into the store (flushed) and the database; None for a duplicate or a bad five."""
        tr = build.transition(m)
        if tr is None:
            inbox.reject("transition of wrong shape")
            return None
        store.append(m.model_dump_json().encode())
        steps.add(m.step)
        return tr

    owed_step = 0
    publish()  # the initial weights (after a restart: those reached, the version continuing)
    pending = False
    while True:
        if stop() and (not lockstep or inbox.q.empty()):
            break
        wait = 0.2 if (lockstep or owed == 0) else 0
        msg = inbox.get(TransitionMsg, cfg.run_id, timeout=wait)
        if msg is None:
            if owed > 0:  # realtime: one chunk of the internal loop, then look again
                n = algo.update(min(owed, chunk))
                owed -= n
                done += n
                if owed == 0:
                    publish()
                    pending = False
                    maybe_checkpoint()
            continue
        if build.transition(msg) is None:  # before it can open a gap in the sequence
            inbox.reject("transition of wrong shape")
            continue
        if msg.step in steps:  # had it already (the store, the MCAP, or sent twice)
            last_seq = max(last_seq, msg.seq)
            continue
        batch = [msg]
        if msg.seq > last_seq + 1:  # some never arrived: the recording has them
            batch = [*_fill_gap(cfg, steps, last_seq + 1, msg.seq, log), msg]
        last_seq = msg.seq
        if pending:  # realtime: a new five interrupts the last step's work
            publish()
            pending = False
        for m in batch:
            tr = take(m)
            if tr is None:
                continue
            plant_time = m.plant_time
            owed_step = owed = algo.observe(tr)
            done = 0
            if lockstep:  # realtime: a backfilled five's work is superseded by the next
                algo.update(owed)
                done, owed = owed, 0
        if lockstep:
            publish()
            maybe_checkpoint()
        else:
            pending = True
            if owed == 0:
                publish()
                pending = False
                maybe_checkpoint()
    if pending:  # the weights reached are the run's last: published and checkpointed
        publish()
    maybe_checkpoint(force=True)
    log.info("stopped: %d transitions, database %d, %d sample updates", algo.n_observed,
             len(getattr(algo, "db", ())), algo.total_updates)
