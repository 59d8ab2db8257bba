"""``irl replay video FILE -o out.gif``: chosen trials of a recording as a video.

Every recorded ``plant/state`` of the chosen trials is drawn (``core/plants/draw.py``) with a
caption: the trial, its step, the reward it arrived with and the weights version of the action
that answered it. ``--speed`` scales plant time (2: twice as fast as the plant ran; a frame per
state, at ``speed / dt`` frames per second). GIF through Pillow always; ``.mp4`` where
``imageio`` with its ffmpeg plugin is installed. The thesis's three plants are drawn; a
``gym:`` plant's recording has no picture of its own yet.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from irl.core.config import RunConfig
from irl.core.plants.draw import frame
from irl.services.recordings import RecordingError, check_recording, iter_messages


def _trials_wanted(spec: list[str], n_trials: int) -> list[int]:
    """Trial numbers (0-based in the recording) from 1-based ``spec``: ``1``, ``last``,
    ``-2`` (second to last) or ``3-5``."""
    out: list[int] = []
    for s in spec:
        if s == "last":
            out.append(n_trials - 1)
        elif s.lstrip("-").isdigit():
            k = int(s)
            out.append(k - 1 if k > 0 else n_trials + k)
        elif "-" in s and all(p.isdigit() for p in s.split("-", 1)):
            a, b = map(int, s.split("-", 1))
            out += range(a - 1, b)
        else:
            raise RecordingError(f"--trials {s!r}: a trial number, 'last', -k or a range a-b")
    bad = [k + 1 for k in out if not 0 <= k < n_trials]
    if bad:
        raise RecordingError(f"--trials: the recording has trials 1-{n_trials}, not {bad}")
    return out


def frames(path: str | Path, trials: list[str]) -> tuple[list[np.ndarray], float]:
    """The captioned frames of the chosen trials, and the plant's control period."""
    rec = check_recording(path)
    cfg = RunConfig.from_recorded(rec.config)
    name = cfg.plant.name
    if name not in ("cartpole", "weightlifting", "mimo"):
        raise RecordingError(f"{path}: no picture for plant {name!r} yet")
    states = [m for _t, m in iter_messages(rec.path, {"plant/state"})]
    versions = {m.step: m.weights_version
                for _t, m in iter_messages(rec.path, {"explorer/action"})}
    n_trials = max((s.trial for s in states), default=-1) + 1
    wanted = set(_trials_wanted(trials, n_trials))
    out = []
    for s in states:
        if s.trial not in wanted:
            continue
        r = "-" if s.reward is None else f"{s.reward:+.3f}"
        caption = (f"trial {s.trial + 1}  step {s.trial_step}  reward {r}  "
                   f"weights v{versions.get(s.step, '-')}")
        out.append(frame(name, s.x, cfg.plant.params, caption=caption))
    if not out:
        raise RecordingError(f"{path}: no states in the chosen trials")
    return out, cfg.plant.dt


def write_video(path: str | Path, out: str | Path, trials: list[str], speed: float = 1.0) -> Path:
    """Write the video; returns its path."""
    if not speed > 0:
        raise RecordingError(f"--speed must be > 0, got {speed}")
    out = Path(out)
    if out.suffix not in (".gif", ".mp4"):
        raise RecordingError(f"{out}: a .gif or .mp4 file")
    imgs, dt = frames(path, trials)
    fps = speed / dt
    if out.suffix == ".gif":
        from PIL import Image

        pil = [Image.fromarray(f) for f in imgs]
        # GIF frame times are in ms, in steps of 10: the nearest, at least 20 ms
        pil[0].save(out, save_all=True, append_images=pil[1:], loop=0,
                    duration=max(20, round(1000 / fps / 10) * 10))
    else:
        try:
            import imageio.v3 as iio

            iio.imwrite(out, np.stack(imgs), fps=fps, codec="libx264")
        except (ImportError, ValueError, OSError) as e:
            raise RecordingError(f"{out}: mp4 needs imageio with ffmpeg "
                                 f"(pip install imageio[ffmpeg]): {e}; .gif works as it is") \
                from None
    return out
