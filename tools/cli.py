"""The ``irl`` command: run a controller (launch, service, router), read and replay its
recordings, learn and train offline, report results. One function per subcommand."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from irl.core.config import ConfigError
from irl.messages import SERVICES
from irl.services.recordings import RecordingError, check_header
from irl.services.store import CheckpointError
from irl.tools.profiles import CLEAR, DEFAULT_PROFILE, build_config, config_from, parse_set


def _average(v: str):
    return CLEAR if v.lower() in ("off", "none") else float(v)


def _run_overrides(a: argparse.Namespace) -> dict:
    o = {
        "clock": a.clock, "seed": a.seed, "stop.trials": a.trials,
        "stop.duration_s": a.duration, "zenoh.base_port": getattr(a, "base_port", None),
        "recordings_dir": a.recordings,
    }
    o.update(parse_set(a.set))
    if a.until is not None:
        o["stop.average"] = a.until
    return o


def _add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default=DEFAULT_PROFILE,
                   help=f"profile name in deploy/profiles or a .toml path ({DEFAULT_PROFILE})")
    p.add_argument("--clock", choices=["lockstep", "realtime"])
    p.add_argument("--seed", type=int)
    p.add_argument("--trials", type=int, help="stop after this many trials")
    p.add_argument("--duration", type=float, help="stop after this many seconds of wall time")
    p.add_argument("--until", type=_average, metavar="AVG|off",
                   help="stop when 10 trials average AVG (step-weighted); 'off' disables")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override any config field, e.g. algorithm.minibatch=64")
    p.add_argument("--recordings", help="directory for the MCAP file (recordings/)")


def _add_live_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--live", action="store_true",
                   help="serve the run live to Foxglove (a WebSocket server; open "
                        "deploy/foxglove/irl.json as the layout)")
    p.add_argument("--live-port", type=int, default=8765, metavar="PORT",
                   help="the Foxglove WebSocket server's port (8765)")
    p.add_argument("--web-port", type=int, metavar="PORT",
                   help="also serve a page that draws the run live, for a plain browser "
                        "(implies --live)")
    p.add_argument("--live-host", default="127.0.0.1", metavar="HOST",
                   help="where the live view listens (loopback; 0.0.0.0 exposes the run, "
                        "its config and weights, to the network without authentication)")


def _live_options(a: argparse.Namespace) -> dict:
    """The live view's config fields (``live.*``) the flags ask for; none without them."""
    if not (a.live or a.web_port is not None):
        return {}
    return {"live.enabled": True, "live.host": a.live_host, "live.port": a.live_port,
            "live.web_port": a.web_port}


def _live_config(a: argparse.Namespace):
    """``irl replay publish``'s live view, from the same flags (None without them)."""
    from irl.core.config import LiveConfig

    o = _live_options(a)
    return LiveConfig(**{k.removeprefix("live."): v for k, v in o.items()}) if o else None


def main(argv: list[str] | None = None) -> None:
    """The ``irl`` command: parse, run the subcommand, answer a bad input with one line."""
    a = parser().parse_args(argv)
    try:
        COMMANDS[a.cmd](a)
    except (ConfigError, FileNotFoundError, RecordingError, CheckpointError) as e:
        print(f"irl: error: {e}", file=sys.stderr)
        sys.exit(2)
    except RuntimeError as e:  # a service failed to start or died; the launcher stopped the rest
        print(f"irl: error: {e}", file=sys.stderr)
        sys.exit(1)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="irl", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)

    p = sub.add_parser("launch", help="run plant, explorer, learner and recorder over Zenoh")
    _add_run_args(p)
    p.add_argument("--run-id", help="run id (default: the profile's, with a time stamp)")
    p.add_argument("--base-port", type=int, help="first of five loopback ports (7447)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--resume", metavar="FILE",
                   help="a new run starting from this recording's database and last weights "
                        "(its config, with any flags given here applied)")
    p.add_argument("--external-plant", action="store_true",
                   help="start every process but the plant and wait for a plant of your own "
                        "on the bus; the run ends when it leaves (docs/plant-protocol.md)")
    p.add_argument("--plant-timeout", type=float, metavar="S",
                   help="with --external-plant: exit 1 if no plant is up within S seconds "
                        "(default: wait until Ctrl-C)")
    _add_live_args(p)

    p = sub.add_parser("learn", help="the learner's algorithm offline on a recording")
    p.add_argument("file")
    p.add_argument("-o", "--out", help="weights JSON (default: FILE's name .weights.json)")
    p.add_argument("--extra-updates", type=int, default=0, metavar="N",
                   help="then N more sample updates of the internal loop over the database")

    p = sub.add_parser("train", help="the same lockstep run in one process, no bus (fast)")
    _add_run_args(p)
    p.add_argument("--seeds", type=int, nargs="+", help="several seeds")
    p.add_argument("--profiles", nargs="+", help="several profiles (instead of --profile)")
    p.add_argument("--jobs", type=int, default=1, help="runs at a time (one core each)")
    p.add_argument("--out", default="runs", help="directory for per-seed JSON curves and PNG")
    p.add_argument("--checkpoint-s", type=float, default=60.0, metavar="S",
                   help="save the run's whole state every S s of wall time (0: every trial); a "
                   "run started again with the same config goes on from it")

    p = sub.add_parser("sweep", help="profiles x seeds x overrides, each run a Ray task")
    p.add_argument("spec", help="a sweep TOML (docs/results/sweeps/*.toml)")
    p.add_argument("--address", help="a running Ray cluster's (default: a local Ray on this "
                   "machine's cores)")
    p.add_argument("--jobs", type=int, help="local Ray: runs at a time (default: the cores)")

    p = sub.add_parser("results", help="results tables and curves from `irl train` outputs")
    p.add_argument("runs", nargs="+", help="JSON files written by irl train or irl sweep, or "
                   "folders of them")
    p.add_argument("--plot", help="PNG of the mean learning curves per algorithm")
    p.add_argument("--first", type=int, help="use only each run's first N trials")
    p.add_argument("--window", type=int, default=10,
                   help="trials per point of the plotted curves (10; the tables always use 10)")
    p.add_argument("--threshold", type=float,
                   help="average reinforcement to reach (default: the plant's, e.g. 0.75)")

    p = sub.add_parser("evaluate", help="evaluate learned weights (irl train's .weights.json)")
    p.add_argument("what", choices=["mimo-robustness", "mimo-gap"],
                   help="mismatched plants (7.4.3), or the cost of exploration and of the "
                        "reference's randomness")
    p.add_argument("weights", nargs="+", help=".weights.json files of MIMO runs")
    p.add_argument("--plants", type=int, default=30, help="random plants per mismatch level")

    p = sub.add_parser("replay", help="read a recording")
    rs = p.add_subparsers(dest="replay_cmd", required=True)
    q = rs.add_parser("summary", help="config, channels, message counts, trials")
    q.add_argument("file")
    q = rs.add_parser("plot", help="learning-curve PNG from the recording alone")
    q.add_argument("file")
    q.add_argument("-o", "--out")
    q = rs.add_parser("recover", help="a finished copy of what an unfinished file holds")
    q.add_argument("file")
    q.add_argument("-o", "--out", help="default: FILE's name .recovered.mcap")
    q = rs.add_parser("video", help="chosen trials drawn frame by frame (.gif; .mp4 with "
                      "imageio's ffmpeg)")
    q.add_argument("file")
    q.add_argument("-o", "--out", required=True, help="out.gif or out.mp4")
    q.add_argument("--trials", nargs="+", default=["1", "last"],
                   help="1-based trial numbers, 'last', -k or a-b (1 last)")
    q.add_argument("--speed", type=float, default=1.0, help="times the plant's own pace")
    q = rs.add_parser("scene", help="a copy of an older recording with the view channels "
                                    "(/scene, /plant/series, /learning_curve) for Foxglove")
    q.add_argument("file")
    q.add_argument("-o", "--out", help="default: FILE's name .scene.mcap")
    q = rs.add_parser("publish", help="a recording back on the bus, with its timing")
    q.add_argument("file")
    q.add_argument("--speed", type=float, default=1.0, help="time scale; 0 = as fast as possible")
    q.add_argument("--run-id", help="run id to publish under (default: the recording's)")
    q.add_argument("--base-port", type=int, help="first port of the peer mesh (the recording's)")
    q.add_argument("--wait-for", nargs="+", metavar="PROCESS",
                   help="first wait for these processes' liveliness tokens of the run")
    q.add_argument("--topics", nargs="+", metavar="PROCESS/TOPIC", help="only these topics")
    _add_live_args(q)

    p = sub.add_parser("service", help="run one process of a run (the launcher does; so do "
                       "you, one process per command, to spread a run over hosts)")
    p.add_argument("name", choices=SERVICES)
    p.add_argument("--config", help="the run's config JSON (as the launcher writes it); "
                   "without it, the run options below build it")
    _add_run_args(p)
    p.add_argument("--run-id", help="run id, the same for every process of the run (required "
                   "without --config)")

    p = sub.add_parser("router", help="a Zenoh router hosted in Python (no zenohd needed)")
    p.add_argument("--config", required=True,
                   help="its JSON5 config, e.g. deploy/zenoh/router.json5")
    p.add_argument("--listen", nargs="+", metavar="ENDPOINT",
                   help="listen on these endpoints instead of the file's, e.g. tcp/0.0.0.0:7447")

    return ap


# -- the subcommands, one function each ----------------------------------------------------


def _launch(a: argparse.Namespace) -> None:
    """``irl launch``: the four processes; then the recording's learning curve beside it."""
    if a.resume:
        check_header(a.resume)  # a bad FILE fails at once, before torch is imported
    if a.plant_timeout is not None and not a.external_plant:
        raise ConfigError("--plant-timeout is for --external-plant (our own plant needs none)")
    from irl.services.launcher import launch

    o = _run_overrides(a) | _live_options(a)
    if a.resume:  # a new run continuing a recording: its config, with the flags applied
        from irl.services.restore import check_resumable, recording_config

        src, _ = recording_config(a.resume)
        o["run_id"] = a.run_id or f"{src.run_id[:44]}-r{time.strftime('%Y%m%d-%H%M%S')}"
        o["persist.resume"] = str(Path(a.resume).resolve())
        cfg = config_from(src.model_dump(mode="json"), o)
        check_resumable(a.resume, cfg)  # a state this run cannot take: one line, nothing started
    else:
        o["run_id"] = a.run_id or \
            f"{build_config(a.profile, o).run_id}-{time.strftime('%Y%m%d-%H%M%S')}"
        cfg = build_config(a.profile, o)
    res = launch(cfg, quiet=a.quiet, external_plant=a.external_plant,
                 plant_timeout=a.plant_timeout)
    if res.recording.exists():
        from irl.services import recordings
        from irl.tools import plots

        try:
            png = plots.plot_recording(recordings.load(res.recording))
            if not a.quiet:
                print(f"learning curve {png}", flush=True)
        except Exception as e:  # an unfinished file: the run's result still stands
            print(f"could not plot {res.recording}: {e}", file=sys.stderr)
    sys.exit(130 if res.interrupted else 0)


def _learn(a: argparse.Namespace) -> None:
    check_header(a.file)  # a bad FILE fails at once, before torch is imported
    from irl.tools.learn import learn, write_weights

    res = learn(a.file, a.extra_updates)
    out = a.out or str(Path(a.file).with_suffix("")) + ".weights.json"
    write_weights(res, out)
    print(f"{out}: {res['algorithm']} after {res['transitions']} transitions "
          f"(database {res['db_size']}), {res['extra_updates']} extra updates"
          + ("; actor equals the last published weights" if res["equals_last_published"] else ""))


def _train(a: argparse.Namespace) -> None:
    from irl.tools.train import train_many

    o = _run_overrides(a)
    cfgs = [build_config(prof, {**o, "seed": seed if seed is not None else a.seed})
            for prof in a.profiles or [a.profile] for seed in a.seeds or [None]]
    train_many(cfgs, a.out, a.jobs, checkpoint_s=a.checkpoint_s)


def _sweep(a: argparse.Namespace) -> None:
    from irl.tools.sweep import sweep

    if sweep(a.spec, address=a.address, jobs=a.jobs):
        raise SystemExit(1)


def _results(a: argparse.Namespace) -> None:
    from irl.tools.results import report

    print(report(a.runs, a.plot, threshold=a.threshold, first=a.first, window=a.window))


def _evaluate(a: argparse.Namespace) -> None:
    from irl.tools.evaluate import mimo_gap, mimo_robustness

    if a.what == "mimo-gap":
        print(mimo_gap(a.weights))
    else:
        print(mimo_robustness(a.weights, plants=a.plants))


def _replay(a: argparse.Namespace) -> None:
    from irl.services import recordings
    from irl.tools import plots, replay

    if a.replay_cmd == "summary":
        print(replay.summary_text(recordings.check_recording(a.file)))
    elif a.replay_cmd == "recover":
        r = replay.recover(a.file, a.out)
        print(f"{r.out}: {r.messages} messages, {r.channels} channels, {r.schemas} "
              f"schemas, {r.metadata} metadata"
              + (" (the source was finished already)" if r.complete else ""))
    elif a.replay_cmd == "video":
        from irl.tools.video import write_video

        out = write_video(a.file, a.out, a.trials, a.speed)
        print(f"wrote {out}")
    elif a.replay_cmd == "scene":
        out, n = replay.add_views(a.file, a.out)
        print(f"wrote {out}: {n} view messages added")
    elif a.replay_cmd == "publish":
        replay.publish(a.file, speed=a.speed, run_id=a.run_id, base_port=a.base_port,
                       wait_for=a.wait_for, topics=set(a.topics) if a.topics else None,
                       live=_live_config(a))
    else:
        print(plots.plot_recording(recordings.check_recording(a.file), a.out))


def _service(a: argparse.Namespace) -> None:
    from irl.services.process import load_run_config, run_service

    if a.config is not None:
        cfg = load_run_config(a.config)
    elif a.run_id is None:
        raise ConfigError("service: give --config, or --run-id with the run options")
    else:
        cfg = build_config(a.profile, {**_run_overrides(a), "run_id": a.run_id})
    run_service(a.name, cfg)


def _router(a: argparse.Namespace) -> None:
    from irl.tools.router import serve

    serve(a.config, a.listen)


COMMANDS = {"launch": _launch, "learn": _learn, "train": _train, "sweep": _sweep,
            "results": _results, "evaluate": _evaluate, "replay": _replay, "service": _service,
            "router": _router}
