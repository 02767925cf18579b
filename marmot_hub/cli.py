"""The `marmot` command: thin argument parsing over the library; user errors exit 2 in one line."""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np

from marmot_hub.errors import MarmotError


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        self.exit(2, f"{self.prog}: error: {message}\n")


def _writable_dir(out: Path) -> Path:
    """Create out (and parents) or fail with one line naming it."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".marmot-write-test"
        probe.touch()
        probe.unlink()
    except OSError as exc:
        raise MarmotError(f"{out}: output folder is not writable ({exc.strerror})") from None
    return out


def _case_study_name(name: str) -> str:
    """argparse type of --case-study: a registered name (the error names the valid ones)."""
    from marmot_hub.case_studies import case_study_names

    if name not in case_study_names():
        raise argparse.ArgumentTypeError(f"unknown case study {name!r}; valid: {', '.join(case_study_names())}")
    return name


def _run_case_study(args, run: Path, preset: str | None = None):
    """The run's case study; its dataset preset checked first where the command records, so that a
    bad preset fails before the run folder is made."""
    from marmot_hub.case_studies import run_case_study
    from marmot_hub.record import load_preset

    case = run_case_study(run, args.case_study)
    if preset is not None:
        load_preset(preset, case)
    _writable_dir(run)
    return case


def _executor(args):
    from marmot_hub.executor import ExecutorConfig, make_executor

    return make_executor(ExecutorConfig(args.executor, args.address, args.workers, args.threads))


def _check_protocol(case):
    from marmot_hub.evaluation.protocol import check_protocol

    check_protocol(case)


def cmd_case_studies(args):
    from marmot_hub.case_studies import case_study_names, get_case_study

    listing = [get_case_study(name).describe() for name in case_study_names()]
    if args.json:
        print(json.dumps(listing))
        return
    for c in listing:
        print(f"{c['name']}: {c['title']}\n  {c['fps']} FPS, camera {c['image_shape'][0]}x{c['image_shape'][1]} RGB, "
              f"actions {', '.join(c['action_names'])} (steering: {c['steering']}), driving model {c['driving_model']}\n"
              f"  tracks: training {', '.join(c['training_tracks'])}; evaluation {', '.join(c['evaluation_tracks'])}\n"
              + "".join(f"  {group}: {', '.join(kinds)}\n" for group, kinds in c["anomalies"].items())
              + f"  presets: {', '.join(c['presets']) or '(none yet)'}")


def cmd_record(args):
    from marmot_hub.record import load_preset, record_evaluation, record_training

    case = _run_case_study(args, args.out, args.preset)
    if args.evaluation:
        _check_protocol(case)
    preset = load_preset(args.preset, case)
    record = record_evaluation if args.evaluation else record_training
    paths = record(preset, args.out, case, args.seed, overwrite=args.overwrite, resume=args.resume, executor=_executor(args))
    for path in paths:
        print(path)


def cmd_drive(args):
    from marmot_hub.case_studies import DEFAULT, get_case_study
    from marmot_hub.sim.episode import summary

    world = get_case_study(args.case_study or DEFAULT).world
    world.circuit(args.circuit)  # validates the name
    if args.mr:
        from marmot_hub.monitors import get_mr

        get_mr(args.mr)
    scenario = world.scenario(args.circuit, args.anomaly, reverse=args.reverse, laps=args.laps)
    if args.model == "expert":
        driver = world.expert()
    else:
        from marmot_hub.models import load_model
        from marmot_hub.sim.drivers import frame_by_frame

        model = load_model(args.model)
        if not model.drives:
            raise MarmotError(f"{args.model}: a {model.architecture} cannot drive; give a driving model folder")
        driver = world.model_driver(_follow_up_driver(model, args.mr, args.seed) if args.mr
                                    else frame_by_frame(model))
    result = summary(world.run_episode(scenario, driver, args.seed))
    print(json.dumps(result) if args.json else "\n".join(f"{k}: {v}" for k, v in result.items()))


def cmd_view(args):
    from marmot_hub.case_studies import DEFAULT, get_case_study
    from marmot_hub.evaluation.plots import camera_views

    case = get_case_study(args.case_study or DEFAULT)
    world = case.world
    world.circuit(args.circuit)
    views = {}
    for anomaly in [None, *args.anomaly]:
        scenario = world.scenario(args.circuit, [anomaly] if anomaly else [], max_seconds=args.seconds)
        views[anomaly or "no anomaly"] = world.run_episode(scenario, world.expert(), args.seed).frames["image"][-1]
    path = camera_views(views, f"{case.name} camera on {args.circuit} after {args.seconds:g} s of the expert's drive", args.out)
    print(path)


def _follow_up_driver(model, mr_name: str, seed: int):
    """The model drives on the MR's follow-up frame; the output relation maps its steering back
    (MR5: a mirrored frame gives the mirrored steering). Paper §4.5's validity check of an MR."""
    from marmot_hub.monitors import get_mr

    relation, rng, steering = get_mr(mr_name), np.random.default_rng(seed), model.steering_index

    def drive(frame):
        command = model.predict(relation.transform(frame, rng)[None])[0]
        command[steering] = relation.expected(np.float32(command[steering]))
        return command

    return drive


def cmd_train(args):
    from marmot_hub.training.zoo import train_companions, train_zoo

    train = train_companions if args.companions else train_zoo
    index = train(args.preset, args.out, _run_case_study(args, args.out), _executor(args))
    print(f"{len(index)} models in {args.out / 'models'} (index.json)")


def cmd_calibrate(args):
    from marmot_hub.frontier.calibration import calibrate_anomalies
    from marmot_hub.record import load_preset

    case = _run_case_study(args, args.run)
    _check_protocol(case)
    preset = load_preset(args.preset, case)
    found = calibrate_anomalies(args.run, preset.evaluation, preset.calibration, case, args.seed, _executor(args))
    _print_frontiers(found, ("group", "kind", "circuit", "placement", "role", "intensity", "paper_level", "oob_rate", "laps"), args)


def cmd_mutate(args):
    from marmot_hub.frontier.mutants import search_mutants
    from marmot_hub.record import load_preset

    case = _run_case_study(args, args.run)
    _check_protocol(case)
    found = search_mutants(args.run, args.preset, load_preset(args.preset, case).evaluation, case, args.seed, _executor(args))
    _print_frontiers(found, ("operator", "parameter", "role", "killed", "p_value", "oob_rate", "steering_correlation",
                             "median_frames_to_oob"), args)


def _print_frontiers(found: list[dict], columns, args):
    if args.json:
        print(json.dumps(found))
        return
    for entry in found:
        print("  ".join(f"{c}={entry[c]}" for c in columns if entry.get(c) is not None))
    print(f"{len(found)} frontiers in {args.run / 'calibration.json'}")


def cmd_score(args):
    from marmot_hub.evaluation import score_run

    if not args.out.is_dir():
        raise MarmotError(f"{args.out}: no such run folder")
    scores = score_run(args.out, executor=_executor(args))
    print(f"{len(scores)} scores of {scores['monitor'].nunique()} monitors in {args.out / 'scores.parquet'}")


def cmd_evaluate(args):
    from marmot_hub.evaluation import evaluate_run

    if not args.run.is_dir():
        raise MarmotError(f"{args.run}: no such run folder")
    from marmot_hub.case_studies import run_case_study

    _check_protocol(run_case_study(args.run))
    metrics = evaluate_run(args.run, args.monitor)
    print(f"{len(metrics['thresholds'])} monitors evaluated: {args.run / 'metrics.json'}, {args.run / 'report.md'}")


def cmd_supervise(args):
    from marmot_hub.case_studies import run_case_study
    from marmot_hub.evaluation import evaluate_run
    from marmot_hub.monitors import MONITOR_NAMES
    from marmot_hub.supervision import ACTIONS, SCALES, SupervisionConfig, supervise_run

    if not args.run.is_dir():
        raise MarmotError(f"{args.run}: no such run folder")
    _check_protocol(run_case_study(args.run))
    config = SupervisionConfig(args.monitor or list(MONITOR_NAMES), args.action or list(ACTIONS), args.latency,
                               tuple(args.scales or SCALES))
    result = supervise_run(args.run, config, _executor(args))
    evaluate_run(args.run)
    redriven = sum(d["redriven"] for d in result["drives"])
    print(f"{len(result['drives'])} supervised drives ({redriven} driven again): {args.run / 'supervision.json'}, "
          f"{args.run / 'report.md'}")


def _scales(text: str) -> list[float]:
    try:
        scales = [float(v) for v in text.split(",")]
    except ValueError:
        scales = []
    if not scales or min(scales) <= 0:
        raise argparse.ArgumentTypeError(f"expected comma-separated positive multiples of the threshold, got {text!r}")
    return scales


def cmd_publish(args):
    from marmot_hub.hub import publish_run

    if not args.run.is_dir():
        raise MarmotError(f"{args.run}: no such run folder")
    for p in publish_run(args.run, args.to, args.namespace):
        state = "new revision" if p["new_revision"] else "unchanged"
        print(f"{p['repo_type']:>7} {p['repo_id']} @ {p['revision'][:12]} ({state})")


def cmd_pull(args):
    from marmot_hub.hub import pull

    record = pull(args.repo_id, args.source, args.out, args.revision, args.repo_type)
    print(f"{record['repo_type']} {record['repo_id']} @ {record['revision']} -> {args.out}")


def cmd_verify(args):
    from marmot_hub.verify import verify

    print(json.dumps(verify(args.path)))


def cmd_import(args):
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.importers import DEFAULT_CASE_STUDY, IMPORTERS

    case = get_case_study(args.case_study or DEFAULT_CASE_STUDY[args.layout])
    for path in IMPORTERS[args.layout](args.src, _writable_dir(args.out), case):
        print(path)


def cmd_benchmark(args):
    from marmot_hub.pipeline import benchmark_settings, run_benchmark

    case = _run_case_study(args, args.out, args.preset)
    settings = benchmark_settings(args.out, args.preset, args.seed, args.threads)  # a resume takes the run's own
    args.seed, args.threads = settings["seed"], settings["threads"]
    run_benchmark(args.preset, args.out, case, args.seed, _executor(args))


def cmd_serve(args):
    from marmot_hub.case_studies import get_case_study
    from marmot_hub.udacity.server import ServeConfig, serve
    from marmot_hub.udacity.session import RecordingLabel

    case = get_case_study(args.case_study or "dave2")
    if not case.drives_udacity_simulator:
        raise MarmotError(f"case study {case.name} does not drive the Udacity simulator (dave2 does)")
    if args.max_laps < 1:
        raise MarmotError(f"--max-laps: expected a positive number of laps, got {args.max_laps}")
    anomaly, _, severity = (args.anomaly or "").partition(":")
    label = RecordingLabel(args.group, args.track, anomaly or None, severity or None)
    serve(case, ServeConfig(args.model, args.monitor, args.threshold_from, args.record, args.resume, label,
                            args.host, args.port, args.max_laps))


def cmd_bench(args):
    from marmot_hub import bench
    from marmot_hub.case_studies import DEFAULT, get_case_study

    run = {"sim": bench.bench_sim, "record": bench.bench_record, "train": bench.bench_train, "monitors": bench.bench_monitors,
           "serve": bench.bench_serve}[args.what]
    result = run(get_case_study(args.case_study or ("dave2" if args.what == "serve" else DEFAULT)))
    print(json.dumps(result, indent=None if args.json else 2))


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="marmot", description="MarMot benchmark and hub for runtime monitors of DNN-driven vehicles")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    def case_study_option(p):
        p.add_argument("--case-study", type=_case_study_name, metavar="NAME",
                       help="registered case study (default: the run's, else leorover; see `marmot case-studies`)")

    def executor_options(p, default="serial"):
        p.add_argument("--executor", choices=["serial", "ray"], default=default,
                       help="run the independent tasks one after the other or on a Ray cluster (default: %(default)s)")
        p.add_argument("--address", metavar="auto|HOST:PORT",
                       help="ray: the cluster to join (default: start one of this machine's cores)")
        p.add_argument("--workers", type=int, metavar="N", help="ray: tasks at once (default: the cluster's CPUs / threads)")
        p.add_argument("--threads", type=int, metavar="N",
                       help="torch threads per task (serial: torch's default; ray: 1); equal threads give equal outputs")

    p = sub.add_parser("case-studies", help="list the registered case studies")
    p.add_argument("--json", action="store_true", help="one JSON list")
    p.set_defaults(func=cmd_case_studies)

    p = sub.add_parser("record", help="record the training (or evaluation) datasets into RUN/datasets")
    case_study_option(p)
    p.add_argument("--preset", required=True, help="preset name (the case study's, see `marmot case-studies`) or a YAML path")
    p.add_argument("--out", required=True, type=Path, help="run folder")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--evaluation", action="store_true",
                   help="record the closed-loop evaluation datasets instead (needs the trained models in RUN/models)")
    mode = p.add_mutually_exclusive_group()
    mode.add_argument("--overwrite", action="store_true", help="replace existing datasets")
    mode.add_argument("--resume", action="store_true", help="continue an interrupted recording")
    executor_options(p)
    p.set_defaults(func=cmd_record)

    p = sub.add_parser("train", help="train the preset's model zoo from RUN/datasets into RUN/models")
    case_study_option(p)
    p.add_argument("--preset", required=True, help="recipe section of the case study's recipes: smoke, quick or paper")
    p.add_argument("--out", required=True, type=Path, help="run folder")
    p.add_argument("--companions", action="store_true",
                   help="train instead the seeds and MC-dropout model of each mutant whose evaluation drive left the road, "
                        "as the preset's mutants recipe asks (`companion_seeds`; needs the evaluation datasets)")
    executor_options(p)
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("drive", help="one closed-loop drive")
    case_study_option(p)
    p.add_argument("--model", required=True, help="model folder, or 'expert'")
    p.add_argument("--circuit", required=True)
    p.add_argument("--laps", type=float, default=1.0)
    p.add_argument("--reverse", action="store_true", help="drive the circuit clockwise")
    p.add_argument("--anomaly", action="append", default=[], metavar="KIND:SEVERITY",
                   help="LeoRover: corruption:severity (from the anomaly onset, 20 s) or environmental[:intensity[:position[:side]]]; "
                        "Dave-2: a weather, rain|fog|snow[:percent] or daynight, for the whole drive")
    p.add_argument("--mr", help="feed the model the follow-up frame of this metamorphic relation (MR1..MR5)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_drive)

    p = sub.add_parser("view", help="what the camera sees: the expert drives under each anomaly, one frame each into a PNG")
    case_study_option(p)
    p.add_argument("--circuit", required=True)
    p.add_argument("--anomaly", action="append", default=[], metavar="ANOMALY", help="one panel per anomaly (as `drive` takes them)")
    p.add_argument("--seconds", type=float, default=30.0, help="the frame shown: this long into the drive")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, type=Path, help="PNG file")
    p.set_defaults(func=cmd_view)

    for name, func, text in (("calibrate", cmd_calibrate, "find each anomaly kind's intensity at the original model's frontier"),
                             ("mutate", cmd_mutate, "search each `auto` mutation operator's weakest killed parameter")):
        p = sub.add_parser(name, help=f"{text} (into RUN/calibration.json)")
        case_study_option(p)
        p.add_argument("--run", required=True, type=Path, help="run folder with trained models")
        p.add_argument("--preset", default="quick", help="preset name or YAML path (default quick)")
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--json", action="store_true", help="the frontiers as one JSON list")
        executor_options(p)
        p.set_defaults(func=func)

    p = sub.add_parser("score", help="score every monitor on every evaluation episode of RUN")
    p.add_argument("--out", required=True, type=Path, help="run folder")
    executor_options(p)
    p.set_defaults(func=cmd_score)

    p = sub.add_parser("evaluate", help="thresholds, metrics, tables, plots and report of a scored run")
    p.add_argument("--run", required=True, type=Path, help="run folder")
    p.add_argument("--monitor", action="append", default=[], metavar="MODULE:FACTORY",
                   help="also score and evaluate a user monitor (repeatable)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("supervise", help="drive every evaluation scenario again with a monitor in the loop and a safety "
                                         "action on its alarms (into RUN/supervision.json and report.md)")
    p.add_argument("--run", required=True, type=Path, help="a scored and evaluated run folder")
    p.add_argument("--monitor", action="append", default=[], metavar="NAME",
                   help="monitor in the loop (repeatable; a name or module:factory evaluated in the run; default: every built-in)")
    p.add_argument("--action", action="append", metavar="NAME",
                   help="safety action on alarm: slow, stop or handover (repeatable; default: every registered action)")
    p.add_argument("--latency", type=int, metavar="FRAMES", help="frames from alarm to effect (default: 0.2 s of frames)")
    p.add_argument("--scales", type=_scales, metavar="S,S,...",
                   help="thresholds swept, as multiples of the run's (default 0.5,0.75,1,1.5,2)")
    executor_options(p)
    p.set_defaults(func=cmd_supervise)

    p = sub.add_parser("publish", help="publish a run's datasets, models (with cards) and results to a hub")
    p.add_argument("--run", required=True, type=Path, help="run folder")
    p.add_argument("--to", required=True, metavar="{local:PATH,hf:NAMESPACE}")
    p.add_argument("--namespace", help="repository namespace (default: marmot, or the hf: namespace)")
    p.set_defaults(func=cmd_publish)

    p = sub.add_parser("pull", help="fetch a dataset or model from a hub into a new folder")
    p.add_argument("repo_id", metavar="REPO_ID", help="NAMESPACE/NAME")
    p.add_argument("--from", dest="source", required=True, metavar="{local:PATH,hf}")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--revision", help="revision (or unique prefix); default: the newest")
    p.add_argument("--repo-type", choices=["dataset", "model"], help="needed only where both exist")
    p.set_defaults(func=cmd_pull)

    p = sub.add_parser("verify", help="check a run, dataset, model or pulled repository (checksums, files, types); changes nothing")
    p.add_argument("path", type=Path)
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("import", help="convert a published raw recording layout into LeRobot datasets")
    p.add_argument("layout", choices=["marmot-zenodo", "udacity-ase22"])
    case_study_option(p)
    p.add_argument("src", type=Path, metavar="SRC")
    p.add_argument("--out", required=True, type=Path)
    p.set_defaults(func=cmd_import)

    p = sub.add_parser("benchmark", help="run every stage of the benchmark (cached)")
    case_study_option(p)
    p.add_argument("--preset", required=True)
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--seed", type=int, help="default: the run's own where it resumes one, else 0")
    executor_options(p, default="ray")  # both cores of a laptop: the drives keep only 1.25 busy (executor.py)
    p.set_defaults(func=cmd_benchmark)

    p = sub.add_parser("serve", help="drive the Udacity simulator: a Socket.IO server on its port, monitors online, laps recorded")
    case_study_option(p)
    p.add_argument("--model", required=True, type=Path, help="driving model folder (RUN/models/NAME)")
    p.add_argument("--monitor", action="append", default=[], metavar="NAME",
                   help="monitor scored online (repeatable; a name or module:factory); the first fills the reply's uncertainty")
    p.add_argument("--threshold-from", type=Path, metavar="RUN", help="a finished run whose metrics.json holds the alarm thresholds")
    p.add_argument("--record", type=Path, metavar="OUT", help="record the drive into a LeRobot dataset, one episode per lap")
    p.add_argument("--resume", action="store_true", help="append the laps to the existing dataset OUT")
    p.add_argument("--group", default="nominal", choices=["nominal", "external_environmental", "internal"],
                   help="what the recorded laps are, for `marmot evaluate` (default nominal)")
    p.add_argument("--anomaly", metavar="KIND[:SEVERITY]", help="the simulator's weather (e.g. rain:50) or a mutant's operator")
    p.add_argument("--track", default="track1", help="the simulator's track, recorded as the circuit (default track1)")
    p.add_argument("--host", default="0.0.0.0")
    p.add_argument("--port", type=int, default=4567)
    p.add_argument("--max-laps", type=int, default=1, help="laps the simulator drives (ThirdEye's MAX_LAPS); then the server stops")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("bench", help="micro-benchmarks, printed as JSON")
    case_study_option(p)
    p.add_argument("what", choices=["sim", "record", "train", "monitors", "serve"],
                   help="serve: per-frame latency through `marmot serve` (the dave2 case study unless given)")
    p.add_argument("--json", action="store_true", help="one compact JSON object")
    p.set_defaults(func=cmd_bench)
    return parser


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (MarmotError, FileExistsError, FileNotFoundError, NotADirectoryError, PermissionError) as exc:
        if os.environ.get("MARMOT_DEBUG"):
            raise
        print(f"marmot {args.command}: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
