"""Reading recordings: ``irl replay summary FILE`` and ``irl replay plot FILE``."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from core.metrics import step_weighted_curve, trials_to_threshold
from messages import TrialEvent, topic_of

THRESHOLDS = {"cartpole": 0.75}


@dataclass
class Recording:
    path: Path
    config: dict = field(default_factory=dict)
    seeds: dict = field(default_factory=dict)
    channels: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    counts: Counter = field(default_factory=Counter)
    trials: list[TrialEvent] = field(default_factory=list)  # end events, in order

    @property
    def rewards(self) -> list[float]:
        return [t.total_reward for t in self.trials]

    @property
    def steps(self) -> list[int]:
        return [t.steps for t in self.trials]


def _raw_messages(f):
    """(schema, channel, message) in file order; an unfinished file (a crashed recorder: no
    summary or footer) is read record by record as far as it is intact."""
    try:
        yield from make_reader(f).iter_messages()
    except McapError:
        f.seek(0)
        try:
            yield from NonSeekingReader(f).iter_messages(log_time_order=False)
        except Exception:  # any damage in the tail (short read, bad chunk) ends the read
            return


def iter_messages(path: Path, topics: set[str] | None = None):
    """(topic, model instance) for every message, decoded with the shared models."""
    with open(path, "rb") as f:
        for _schema, channel, message in _raw_messages(f):
            t = topic_of(channel.topic)
            if t is None or (topics is not None and t.suffix not in topics):
                continue
            yield t.suffix, t.model.model_validate_json(message.data)


def load(path: str | Path) -> Recording:
    path = Path(path)
    rec = Recording(path)
    with open(path, "rb") as f:
        reader = make_reader(f)
        try:
            for meta in reader.iter_metadata():
                if meta.name == "run":
                    rec.config = json.loads(meta.metadata["config"])
                    rec.seeds = json.loads(meta.metadata["seeds"])
            summary = reader.get_summary()
        except McapError:  # unfinished: counts and config come from the messages below
            summary = None
        if summary is not None:
            schemas = summary.schemas
            for ch in summary.channels.values():
                rec.channels[ch.topic] = schemas[ch.schema_id].name if ch.schema_id else ""
            if summary.statistics:
                for ch_id, n in summary.statistics.channel_message_counts.items():
                    rec.counts[summary.channels[ch_id].topic] = n
    for suffix, msg in iter_messages(path, None if summary is None else {"plant/trial"}):
        if summary is None:
            rec.counts[f"irl/{msg.run_id}/{suffix}"] += 1
            rec.channels.setdefault(f"irl/{msg.run_id}/{suffix}", "")
            if suffix == "recorder/meta":
                rec.config, rec.seeds = msg.config, msg.seeds
        if suffix == "plant/trial" and msg.kind == "end":
            rec.trials.append(msg)
    return rec


def summary_text(rec: Recording) -> str:
    lines = [f"recording {rec.path}"]
    cfg = rec.config
    if cfg:
        a = cfg.get("algorithm", {})
        lines.append(
            f"run {cfg.get('run_id')}  seed {cfg.get('seed')}  clock {cfg.get('clock')}  "
            f"plant {cfg.get('plant', {}).get('name')}  algorithm {a.get('name')}"
        )
        lines.append("config " + json.dumps(cfg, sort_keys=True))
        lines.append("seeds  " + json.dumps(rec.seeds, sort_keys=True))
    lines.append("channels:")
    for topic, schema in sorted(rec.channels.items()):
        lines.append(f"  {topic:<40} {schema:<22} {rec.counts.get(topic, 0):>9} messages")
    lines.append(f"trials: {len(rec.trials)}")
    lines.append(f"  {'trial':>5} {'steps':>6} {'total':>9} {'mean':>7}  end")
    for t in rec.trials:
        mean = t.total_reward / max(t.steps, 1)
        lines.append(f"  {t.trial:>5} {t.steps:>6} {t.total_reward:>9.2f} {mean:>7.3f}  {t.reason}")
    if len(rec.trials) >= 10:
        curve = step_weighted_curve(rec.rewards, rec.steps)
        plant = cfg.get("plant", {}).get("name", "")
        thr = THRESHOLDS.get(plant)
        line = f"step-weighted average of the last 10 trials: {curve[-1]:.3f}"
        if thr is not None:
            hit = trials_to_threshold(rec.rewards, rec.steps, thr)
            line += f"; reached {thr} after {hit} trials" if hit else f"; {thr} not reached"
        lines.append(line)
    return "\n".join(lines)


def plot(rec: Recording, out: str | Path | None = None, window: int = 10) -> Path:
    """The recording's learning curve (PNG beside it unless ``out`` is given)."""
    out = Path(out) if out else rec.path.with_suffix(".png")
    return plot_curve(rec.rewards, rec.steps, rec.config, out, window)


def plot_curve(rewards, steps, config: dict, out: Path, window: int = 10) -> Path:
    """Step-weighted average reinforcement over `window` trials vs trial, per-trial means."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(8, 4.5), dpi=110)
    r, s = np.asarray(rewards), np.asarray(steps)
    if len(r):
        trial = np.arange(1, len(r) + 1)
        ax.plot(trial, r / np.maximum(s, 1), ".", ms=3, alpha=0.35, color="grey",
                label="per-trial mean reward")
        curve = step_weighted_curve(r, s, window)
        if len(curve):
            ax.plot(trial[window - 1:], curve, lw=2, label=f"step-weighted, {window} trials")
    plant = config.get("plant", {}).get("name", "")
    if plant in THRESHOLDS:
        thr = THRESHOLDS[plant]
        ax.axhline(thr, ls="--", color="k", lw=1, label=f"threshold {thr}")
    a = config.get("algorithm", {}).get("name", "?")
    ax.set(xlabel="trial", ylabel="average reinforcement",
           title=f"{plant} / {a} / seed {config.get('seed')} ({config.get('clock')})",
           ylim=(-1.5, 1.1))
    return save_figure(fig, ax, out)


def save_figure(fig, ax, out: Path) -> Path:
    """The common finish of every learning-curve figure."""
    import matplotlib.pyplot as plt

    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    fig.savefig(out)
    plt.close(fig)
    return out
