"""Every command that reads a file answers a bad one -- missing, empty, random bytes, a file of
another kind -- with one line on stderr, ``irl: error: ...``, and exit code 2: no traceback."""

from __future__ import annotations

import json
import random
import subprocess
import sys
from pathlib import Path

import pytest

MCAP, JSON = "mcap", "json"
# The command line of each, with FILE for the bad file, and the kind of file it expects.
COMMANDS = {
    "replay summary": (["replay", "summary", "FILE"], MCAP),
    "replay plot": (["replay", "plot", "FILE"], MCAP),
    "replay recover": (["replay", "recover", "FILE"], MCAP),
    "replay publish": (["replay", "publish", "FILE"], MCAP),
    "learn": (["learn", "FILE"], MCAP),
    "launch --resume": (["launch", "--resume", "FILE"], MCAP),
    "results": (["results", "FILE"], JSON),
    "evaluate mimo-gap": (["evaluate", "mimo-gap", "FILE"], JSON),
    "service plant --config": (["service", "plant", "--config", "FILE"], JSON),
    "router --config": (["router", "--config", "FILE"], JSON),
}
MCAP_MAGIC = b"\x89MCAP0\r\n"
RANDOM = random.Random(0).randbytes(600)
# A JSON file like an `irl train` run's, cut short (no terminal column, no algorithm): never an
# MCAP file, nor a run config, weights or Zenoh config, nor a whole run.
RUN_JSON = {"config": {"plant": {"name": "cartpole"}}, "columns": ["steps", "total_reward"],
            "trials": [[200, 12.5]]}


def foreign_mcap(path: Path) -> None:
    """A valid MCAP file that is not a recording of an irl run."""
    from mcap.writer import Writer

    with open(path, "wb") as f:
        w = Writer(f)
        w.start(profile="", library="test")
        ch = w.register_channel(topic="/other", message_encoding="json", schema_id=0)
        w.add_message(ch, log_time=1, data=b"{}", publish_time=1)
        w.finish()


def bad_file(tmp: Path, kind: str, expects: str) -> Path:
    path = tmp / ("input.mcap" if expects == MCAP else "input.json")
    if kind == "empty":
        path.write_bytes(b"")
    elif kind == "random":
        path.write_bytes(RANDOM)
    elif kind == "other-kind":  # JSON for a recording, an MCAP file for a JSON argument
        path.write_bytes(json.dumps(RUN_JSON).encode() if expects == MCAP
                         else MCAP_MAGIC + RANDOM)
    elif kind == "foreign-mcap":
        foreign_mcap(path)
    elif kind == "other-json":  # JSON of another kind (for `irl results`: a run cut short)
        path.write_text(json.dumps(RUN_JSON))
    elif kind == "json-list":
        path.write_text("[1, 2, 3]\n")
    else:
        assert kind == "missing"
    return path


CASES = [(name, kind)
         for name, (_argv, expects) in COMMANDS.items()
         for kind in ["missing", "empty", "random", "other-kind"]
         + (["foreign-mcap"] if expects == MCAP else ["other-json", "json-list"])]


def run_irl(args: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "irl.tools", *args], cwd=cwd,
                          capture_output=True, text=True, timeout=60)


@pytest.mark.parametrize(("name", "kind"), CASES, ids=[f"{n}-{k}" for n, k in CASES])
def test_a_bad_file_is_one_line_and_exit_2(tmp_path, name, kind):
    argv, expects = COMMANDS[name]
    path = bad_file(tmp_path, kind, expects)
    before = sorted(tmp_path.iterdir())
    r = run_irl([path.name if a == "FILE" else a for a in argv], tmp_path)
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert "Traceback" not in r.stderr, r.stderr
    assert len(lines) == 1 and lines[0].startswith("irl: error: "), r.stderr
    assert r.stdout == ""
    assert sorted(tmp_path.iterdir()) == before  # nothing written beside it (recover, learn)


def test_a_run_json_that_is_not_a_run_names_what_is_missing(tmp_path):
    (tmp_path / "run.json").write_text(json.dumps(RUN_JSON))
    r = run_irl(["results", "run.json"], tmp_path)
    assert r.returncode == 2 and "run.json is not an `irl train` run JSON" in r.stderr


def test_replay_publish_fails_on_a_bad_file_before_any_bus(tmp_path, monkeypatch, capsys):
    from irl.tools import cli, replay

    def no_bus(*_a, **_k):
        raise AssertionError("a Zenoh session was opened for a bad file")

    monkeypatch.setattr(replay, "Bus", no_bus)
    for kind in ("missing", "empty", "random", "other-kind", "foreign-mcap"):
        path = bad_file(tmp_path, kind, MCAP)
        with pytest.raises(SystemExit) as e:
            cli.main(["replay", "publish", str(path)])
        assert e.value.code == 2, kind
        assert capsys.readouterr().err.startswith("irl: error: ")
        path.unlink(missing_ok=True)
