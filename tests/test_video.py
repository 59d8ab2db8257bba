"""``irl replay video``: chosen trials of a recording drawn frame by frame."""

from __future__ import annotations

import pytest
from PIL import Image

from irl.services.recordings import RecordingError, iter_messages
from irl.tools.video import write_video


def test_a_gif_of_the_first_and_last_trials_has_a_frame_per_state(lockstep_recording,
                                                                   tmp_path) -> None:
    _cfg, res = lockstep_recording
    states = [m for _t, m in iter_messages(res.recording, {"plant/state"})]
    last = max(s.trial for s in states)
    want = sum(s.trial in (0, last) for s in states)
    out = write_video(res.recording, tmp_path / "v.gif", ["1", "last"], speed=4.0)
    with Image.open(out) as gif:
        assert gif.n_frames == want
        assert gif.info["duration"] == 20  # 0.1 s a state at 4x: 25 ms, GIF's 10 ms steps
        gif.seek(0)
        first = gif.convert("RGB").tobytes()
        gif.seek(want - 1)
        assert gif.convert("RGB").tobytes() != first


@pytest.mark.parametrize(("trials", "said"), [(["99"], r"not \[99\]"), (["x"], "a trial number")])
def test_bad_trial_choices_are_one_line(lockstep_recording, tmp_path, trials, said) -> None:
    _cfg, res = lockstep_recording
    with pytest.raises(RecordingError, match=said):
        write_video(res.recording, tmp_path / "v.gif", trials)


def test_the_command_line_writes_it_or_says_why_not_in_one_line(lockstep_recording, tmp_path,
                                                                capsys) -> None:
    from irl.tools.cli import main

    _cfg, res = lockstep_recording
    main(["replay", "video", str(res.recording), "-o", str(tmp_path / "a.gif"), "--trials", "2"])
    assert (tmp_path / "a.gif").stat().st_size > 0
    with pytest.raises(SystemExit) as e:
        main(["replay", "video", str(res.recording), "-o", str(tmp_path / "a.avi")])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "a .gif or .mp4 file" in err
