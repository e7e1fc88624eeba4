"""The `vhgrasp` command line.

    vhgrasp world [--object NAME] [--objects DIR] [--seed S] [--config station.yaml] [--replay out.html]
                  [--meshcat [--realtime]]
    vhgrasp reconstruct [--object NAME] [--objects DIR] --touches N --seed S --out DIR
    vhgrasp run --object NAME [--objects DIR] --touches N --scorer dnn|dnn+check|baseline --seed S --replay out.html
                [--meshcat [--realtime]]   (live: prints the Meshcat URL)
    vhgrasp demo [--meshcat]     (run on configs/demo.yaml: the can, one touch, replay in out/demo.html)
    vhgrasp generate --objects DIR --split train --scenes N --seed S --out DIR [--workers W] [--backend ray]
                     [--scenario FILE]   (its station, e.g. configs/perfect_depth.yaml, and generation)
    vhgrasp train --data DIR --val DIR --epochs N --out DIR [--config FILE] [--resume] [--keep-epochs]
                  [--scenario FILE]   (its training and random_seed)
    vhgrasp average CKPT CKPT [CKPT ...] --out CKPT   (the mean of their weights)
    vhgrasp evaluate --objects DIR --touches 0..5 --trials N --scorer dnn,baseline --seed S --out DIR [--mode fc|lift]
                     [--resume]   (go on from an unfinished run in --out)
                     [--workers W] [--backend ray [--address A]]
    vhgrasp objects [--objects DIR]

Scenarios: every command but average and objects starts from a `systems.scenario.Scenario`
(the station, the pipeline, the evaluation, the generation, the training, one random_seed):
the defaults, then each `--scenario FILE` in order (configs/demo.yaml,
configs/paper_evaluation.yaml, ...), then `--scenario-text '{...}'`, then the station file
of `--config` (train: its TrainConfig files, over the scenario's training), then the
command's own options. Each command then calls a typed function with what it built
(`run_pipeline(PipelineConfig)`, `evaluate.run_evaluate(EvaluationConfig, ...)`,
`run_generate(GenerationConfig, SceneGenerator(SceneConfig, StationConfig))`, `run_train(TrainConfig,
...)`).

Exit codes: 0 done; 1 `run`/`demo` ran but the object was not lifted (the reason is
printed); 2 bad input; 130 interrupted (Ctrl-C, SIGINT); 143 terminated (SIGTERM). Every
bad input (an option out of its range, an output path that cannot be written, a YAML
setting of the wrong type, an unknown object, a broken mesh or dataset shard, a checkpoint
that does not fit its features, an unreachable pose, a signing key others can read) ends
with one line on stderr naming what is wrong and what to do, and no traceback: argparse's
errors through `OneLineErrorParser`, the rest as the exception classes of USER_ERRORS, which
`main` turns into that line (`error_line`: at most 300 characters, `vhgrasp.messages.bounded`).
Whatever can be checked without the work (options, paths, the scenario and configuration
files, the object's mesh) is checked before any simulation or training, and what needs
neither torch nor pydrake before either is imported: the options (each count in the range its
settings field declares), the output paths, then the files as text and YAML
(`_check_inputs_up_front`), then the scenario.

Interrupts: Ctrl-C and SIGTERM end every command the same way (`vhgrasp.interrupts`): the
work unwinds (worker processes ended at once, no temporary file left), and `main` writes one
line on stderr, what the command kept and how to go on (`--resume`, or the same
`generate` again), with no traceback.

Start-up: the parser and `vhgrasp objects` import numpy and the light modules alone
(the options live in apps.generate, apps.train and apps.evaluate; they and the settings
they take from vhgrasp.learning.dataset, vhgrasp.learning.train_config and vhgrasp.evaluation.evaluate import no
torch, pydrake, numba, matplotlib, trimesh or scipy at import time; the
scenario schema, which holds Drake's structs, is imported by the commands that load one);
each command imports what it runs. tests/test_cli_startup.py keeps it so,
benchmarks/bench_startup.py times it.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import sys
import warnings
from pathlib import Path

from apps.argument_types import float_in_range, int_in_range, path_argument
from vhgrasp.config import SEED_RANGE, check_output_file, check_output_folder
from vhgrasp.interrupts import INTERRUPTS, interrupt_exit_code, sigterm_raises
from vhgrasp.messages import bounded


class OneLineErrorParser(argparse.ArgumentParser):
    """argparse's parser whose errors are one line on stderr (and exit code 2, as argparse's):
    what is wrong and where the help is, without the usage block, bounded as every error line
    (`vhgrasp.messages.bounded`: an option's value can be megabytes)."""

    def error(self, message: str):
        self.exit(2, bounded(f"{message}; see `{self.prog} --help`", prefix=f"{self.prog}: ") + "\n")


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", type=path_argument, action="append", default=[], metavar="FILE",
                        help="a scenario YAML file (station, pipeline, evaluation: systems/scenario.py), e.g. "
                             "configs/demo.yaml; repeat it to layer files, each over the ones before")
    parser.add_argument("--scenario-text", metavar="YAML",
                        help="scenario settings over the files, e.g. '{station: {object_name: box}}'")


def _add_object_arguments(parser: argparse.ArgumentParser) -> None:
    _add_scenario_arguments(parser)
    parser.add_argument("--object", help="object name (default: the scenario's, the procedural soup-can cylinder); "
                        "`vhgrasp objects` lists them")
    parser.add_argument("--objects", type=path_argument,
                        help="a mesh folder with index.csv (the format of shared/objects)")
    parser.add_argument("--seed", type=int_in_range(*SEED_RANGE), default=None,
                        help="random stable pose, yaw and scale of the object (default: canonical); "
                             f"0..{SEED_RANGE[1]}")
    parser.add_argument("--config", type=path_argument,
                        help="YAML file of StationConfig settings over the scenario's station")


def _scenario(args, files: tuple[Path, ...] = (), station_file: bool = True):
    """The command's scenario: `files`, then the --scenario files in order, then
    --scenario-text, then (with `station_file`) the station settings of --config (each over
    the ones before)."""
    _check_inputs_up_front(args)
    from systems.scenario import load_scenario

    scenario = load_scenario([*files, *args.scenario], args.scenario_text)
    if station_file and getattr(args, "config", None):
        from vhgrasp.config import load_config
        from vhgrasp.robot.station_config import StationConfig

        scenario = dataclasses.replace(
            scenario, station=load_config(StationConfig, filename=args.config, defaults=scenario.station))
    return scenario


def _check_inputs_up_front(args) -> None:
    """The files a command reads, checked before the scenario's schema (which holds the pipeline
    and so pydrake) is imported, so that a broken one is answered in a fraction of a second: the
    --scenario and --config files and the --scenario-text as text and YAML (a regular UTF-8 file,
    its syntax, depth and expanded size: `vhgrasp.config.check_yaml_input`), the --checkpoint
    file, the --objects folder's index.csv and a --names object list."""
    from vhgrasp.config import ConfigError, check_yaml_input
    from vhgrasp.input_files import regular_file

    if getattr(args, "checkpoint", None):
        regular_file(args.checkpoint, "--checkpoint", ConfigError,
                     remedy="train one with `vhgrasp train` or use the shipped models/scorer/scorer.pt")
    configs = getattr(args, "config", None) or []  # train's: a list of TrainConfig files
    for path in [*args.scenario, *(configs if isinstance(configs, list) else [configs])]:
        check_yaml_input(filename=path)
    if args.scenario_text is not None:
        check_yaml_input(data=args.scenario_text, where="--scenario-text")
    names = [name.strip() for name in str(getattr(args, "names", None) or "").split(",") if name.strip()]
    object_list = names[0] if len(names) == 1 and names[0].endswith(".csv") else None
    if getattr(args, "objects", None) or object_list:
        from vhgrasp.scene.objects import ObjectLibrary, names_from_csv

        if args.objects:
            ObjectLibrary(args.objects)
        if object_list:
            names_from_csv(Path(object_list))


def _with_object_options(scenario, args):
    """The scenario with --object, --objects and --seed (the object's pose) put into its station."""
    changes = {}
    if args.object:
        changes["object_name"] = args.object
    if args.objects:
        changes["objects_dir"] = str(args.objects)
    if args.seed is not None:
        changes["object_seed"] = args.seed
    return dataclasses.replace(scenario, station=dataclasses.replace(scenario.station, **changes))


def _check_object(config) -> None:
    """Loads the station's object as the station will (its mesh checked: readable, finite, a
    volume, a size the hand and the table can take), before any simulation is built."""
    config.load_object()


def _check_network(checkpoint) -> None:
    """The network's checkpoint before any simulation, read as every command reads it
    (`load_checkpoint`: its layout, shapes and settings checked); one whose metadata records
    no training is named in a warning (its scores would be noise)."""
    from vhgrasp.learning.scorer import load_checkpoint, untrained_note
    from vhgrasp.learning.scorer_names import DEFAULT_CHECKPOINT

    path = checkpoint or DEFAULT_CHECKPOINT
    _, _, meta = load_checkpoint(path)
    note = untrained_note(path, meta)
    if note:
        warnings.warn(note, stacklevel=2)


def _live_meshcat(args):
    """With --meshcat, a Meshcat on localhost, its URL printed (the view stays in the browser
    after the run); without it, none (nothing listens on a port unless a replay is recorded)."""
    if not args.meshcat:
        return None
    from systems.replay import make_meshcat

    meshcat = make_meshcat()
    print(f"meshcat: open {meshcat.web_url()} in a browser", flush=True)
    return meshcat


def _add_live_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--meshcat", action="store_true",
                        help="show the simulation live in Meshcat (prints its URL; localhost only)")
    parser.add_argument("--realtime", action="store_true", help="pace the simulation at real time (with --meshcat)")


def _cmd_world(args) -> int:
    check_output_file(args.replay, "--replay")
    config = _with_object_options(_scenario(args), args).station
    from systems.pipeline import check_liftable

    check_liftable(config)  # the script lifts the object
    _check_object(config)
    from apps.world import WorldScriptConfig, run_world

    result = run_world(config, WorldScriptConfig(grasp_yaw=args.grasp_yaw), replay=args.replay,
                       meshcat=_live_meshcat(args), realtime=args.realtime)
    print(result.summary())
    return 0


def _cmd_reconstruct(args) -> int:
    check_output_folder(args.out, "--out")
    scenario = _with_object_options(_scenario(args), args)
    _check_object(scenario.station)
    from apps.reconstruct import reconstruct, write_reconstruction

    touches = scenario.pipeline.touches if args.touches is None else args.touches
    seed = scenario.pipeline.seed if args.seed is None else args.seed
    result = reconstruct(scenario.station, touches=touches, seed=seed)
    paths = write_reconstruction(result, args.out)
    print(result.summary())
    print(f"chamfer_distance: {result.chamfer * 1000:.2f} mm")
    print("wrote " + ", ".join(str(p) for p in paths.values()))
    return 0


def pipeline_config_from_arguments(args):
    """The `PipelineConfig` that `vhgrasp run` (or `demo`: configs/demo.yaml first) runs: the
    scenario, with --object, --objects, --seed (the object's pose and the pipeline's seed),
    --touches, --scorer and --checkpoint put in."""
    from vhgrasp.paths import CONFIGS_DIR

    scenario = _with_object_options(_scenario(args, (CONFIGS_DIR / "demo.yaml",) if args.command == "demo" else ()),
                                    args)
    if args.checkpoint:
        scenario = dataclasses.replace(scenario, checkpoint=str(args.checkpoint))
    changes = {name: getattr(args, name) for name in ("touches", "scorer", "seed") if getattr(args, name) is not None}
    return dataclasses.replace(scenario.pipeline, **changes)


def _cmd_run(args) -> int:
    check_output_file(args.replay, "--replay")
    check_output_file(args.figure, "--figure")
    config = pipeline_config_from_arguments(args)
    _check_object(config.station)
    if config.scorer != "baseline":  # the network's checkpoint (its shapes and settings) before the simulation
        _check_network(config.checkpoint)
    from systems.pipeline import run_pipeline

    result = run_pipeline(config, replay=args.replay, meshcat=_live_meshcat(args), realtime=args.realtime)
    print(result.summary())
    if args.figure and result.report.knowledge.estimates:
        from systems.figures import write_run_figure

        drawn = write_run_figure(result, args.figure, object_name=config.station.object_name or "")
        print(f"figure: {drawn.path}")
    return 0 if result.lifted else 1


def _cmd_generate(args) -> int:
    from apps.generate import generation_config_from_arguments, scene_config_from_arguments
    from vhgrasp.learning.dataset import DatasetError, check_generation_inputs, run_generate

    check_output_folder(args.out, "--out")
    if args.replan_from and Path(args.replan_from).resolve() == Path(args.out).resolve():
        raise DatasetError("--replan-from and --out must be different folders (the source is read, not rewritten); "
                           "choose another --out")
    if (args.retouch or args.relabel) and not args.replan_from:
        flag = "--retouch" if args.retouch else "--relabel"
        raise DatasetError(f"{flag} redoes part of a stored dataset: use it with --replan-from DIR")
    scenario = _scenario(args)
    config = generation_config_from_arguments(args, scenario.generation)
    check_generation_inputs(config)  # the folders and the objects, ahead of the simulation's modules
    from apps.scenes import ReplanScene, SceneGenerator

    # The scenes are made in the scenario's station (its camera and depth noise, plant, table,
    # robot), each with its own object, spot and yaw put in.
    scene_config = scene_config_from_arguments(args, scenario.generation.scene)
    if config.replan_from:
        return run_generate(config, ReplanScene(str(Path(config.replan_from).resolve()), scene_config,
                                                retouch=args.retouch, relabel=args.relabel, station=scenario.station))
    return run_generate(config, SceneGenerator(scene_config, scenario.station))


def _cmd_train(args) -> int:
    from apps.train import train_config_from_arguments
    from vhgrasp.learning.train_config import check_train_inputs

    check_train_inputs(data=args.data, out=args.out, val=args.val, init=args.init,  # before torch is imported
                       resume=args.resume)
    # The scenario's training settings (--config holds TrainConfig files here, not a station's).
    # Without --scenario and --scenario-text they are the default scenario's, TrainConfig(), and
    # the schema (pydrake) is not imported into the training process.
    if args.scenario or args.scenario_text is not None:
        base = _scenario(args, station_file=False).training
    else:
        _check_inputs_up_front(args)
        base = None
    config = train_config_from_arguments(args, base)
    from vhgrasp.learning.train import run_train

    return run_train(config, args.data, args.out, val=args.val, resume=args.resume, progress=not args.no_progress,
                     allow_object_overlap=args.allow_object_overlap)


def _cmd_average(args) -> int:
    check_output_file(args.out, "--out")
    from vhgrasp.learning.scorer import average_checkpoints, load_checkpoint

    path = average_checkpoints(args.checkpoints, args.out)
    _, _, meta = load_checkpoint(path)
    epochs = ", ".join(f"{m['path']} (epoch {m['epoch']})" for m in meta["extra"]["averaged_from"])
    print(f"wrote {path}: the mean of the weights of {epochs}")
    return 0


def evaluation_scenario_from_arguments(args):
    """The scenario that `vhgrasp evaluate` evaluates: the scenario files and text, the
    station file of --config, then --objects (the station's mesh folder), --names (the
    scenario's objects), --checkpoint and the protocol's options (its `evaluation`)."""
    from apps.evaluate import evaluation_config_from_arguments
    from vhgrasp.evaluation import evaluate

    scenario = _scenario(args)
    changes = {"evaluation": evaluation_config_from_arguments(args, scenario.evaluation)}
    if args.objects:
        changes["station"] = dataclasses.replace(scenario.station, objects_dir=str(args.objects))
    if args.names:
        names = [n.strip() for n in args.names.split(",") if n.strip()]
        if not names:
            raise evaluate.EvaluationError(f"--names {args.names!r} names no object; give names, e.g. "
                                           "--names cylinder,box, or a CSV with a 'name' column")
        changes["objects"] = tuple(names)
    if args.checkpoint:
        changes["checkpoint"] = str(args.checkpoint)
    return dataclasses.replace(scenario, **changes)


def _unfinished_trials(out: Path, settings: str, resume: bool) -> list:
    """The partial trials in `out` an evaluation with `settings` (`vhgrasp.evaluation.evaluate.fc_settings`,
    `apps.lift_evaluation.lift_settings`) goes on from (with --resume), or [] for a fresh start;
    refuses (exit code 2) to overwrite an unfinished evaluation without --resume, and to resume
    one made with other settings."""
    from vhgrasp.config import ConfigError
    from vhgrasp.evaluation.report import PARTIAL_TRIALS, read_partial_trials

    try:
        trials, made_with = read_partial_trials(out)
    except ValueError as error:
        raise ConfigError(f"--out {out}: {error}; remove it or choose another --out") from None
    if not resume:
        if trials:
            raise ConfigError(f"--out {out} holds an unfinished evaluation ({len(trials)} trial rows in "
                              f"{PARTIAL_TRIALS}); add --resume to go on with it, or choose another --out")
        return []
    if not trials:
        print(f"--resume: no unfinished evaluation in {out}; starting from the first run")
        return []
    if made_with != settings:
        raise ConfigError(f"--resume: the {len(trials)} trial rows in {out / PARTIAL_TRIALS} were made with other "
                          "settings (scenario, seed, pipeline or network weights); resume with the settings "
                          "they were made with, or choose another --out")
    print(f"--resume: {len(trials)} trial rows done in {out}; running the rest")
    return trials


def _evaluation_out(args) -> Path:
    """The report folder of `vhgrasp evaluate`: --out, else out/ and the --scenario files' names."""
    return args.out or Path("out") / ("-".join(path.stem for path in args.scenario) or "evaluate")


def _cmd_evaluate(args) -> int:
    from vhgrasp.evaluation import evaluate
    from vhgrasp.evaluation import report as evaluation_report
    from vhgrasp.workers import check_backend

    # The options first (a bad count, list or backend is refused in a fraction of a second,
    # ahead of the scenario's schema, which imports pydrake), then the paths, then the files.
    workers = evaluate.parse_workers(args.workers)
    if args.touches is not None:
        evaluate.parse_touches(args.touches)
    if args.scorer is not None:
        evaluate.parse_scorers(args.scorer)
    check_backend(args.backend, args.address)
    out = _evaluation_out(args)
    check_output_folder(out, "--out")
    if args.cache:  # its signing key before any work: in a worker, a refused key would fail every trial
        from vhgrasp.signed_files import signing_key

        check_output_folder(args.cache, "--cache")
        signing_key()
    scenario = evaluation_scenario_from_arguments(args)
    config, station = scenario.evaluation, scenario.station
    from vhgrasp.learning.scorer_names import uses_network

    if uses_network(config.scorers):
        _check_network(scenario.checkpoint)
    if config.mode == "fc":
        import functools

        from apps.reconstruct import observe
        from systems.station import station_kinematics

        settings = evaluate.fc_settings(config, station, scenario.checkpoint)
        made = _unfinished_trials(out, settings, args.resume)
        # Each observation's station is the scenario's with its object (a partial of a module
        # function: workers can receive it).
        return evaluate.run_evaluate(config, observe, objects=scenario.objects, objects_dir=station.objects_dir,
                                     out=out, kinematics_fn=station_kinematics,
                                     station_config_fn=functools.partial(dataclasses.replace, station),
                                     checkpoint=scenario.checkpoint, cache_dir=args.cache, workers=workers,
                                     backend=args.backend, address=args.address, progress=not args.no_progress,
                                     settings=settings, made=made)
    from apps.lift_evaluation import evaluate_lift, lift_settings
    from vhgrasp.scene.objects import resolve_objects

    objects = resolve_objects(Path(station.objects_dir) if station.objects_dir else None, scenario.objects)
    settings = lift_settings(config, scenario.pipeline)
    done = _unfinished_trials(out, settings, args.resume)
    out.mkdir(parents=True, exist_ok=True)
    result = evaluate_lift(objects, config, scenario.pipeline, progress=not args.no_progress, workers=workers,
                           on_trial=lambda trials: evaluation_report.write_partial_trials(trials, out, settings),
                           done=done, backend=args.backend, address=args.address)
    evaluation_report.write_and_print_report(result, config, out)
    return 0


def _cmd_objects(args) -> int:
    from vhgrasp.scene.objects import TRAINING_SHAPE_NAMES, ObjectLibrary

    names = TRAINING_SHAPE_NAMES if args.training_shapes else ObjectLibrary(args.objects).names()
    for name in names:
        print(name)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineErrorParser(prog="vhgrasp", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)

    world = commands.add_parser("world", help="the station with a scripted grasp; writes a replay")
    _add_object_arguments(world)
    world.add_argument("--grasp-yaw", type=float_in_range(), default=0.0, help="hand rotation about the vertical (rad)")
    world.add_argument("--replay", type=path_argument, help="write a self-contained HTML replay here")
    _add_live_arguments(world)
    world.set_defaults(run=_cmd_world)

    rec = commands.add_parser("reconstruct", help="S1..S3: camera view, touches, GPIS; writes meshes and a PNG")
    _add_object_arguments(rec)
    rec.add_argument("--touches", type=int, choices=range(6), metavar="0..5",
                     help="number of touches (0..5; default: the scenario pipeline's, 1)")
    rec.add_argument("--out", type=path_argument, default=Path("out/reconstruct"), help="output folder")
    rec.set_defaults(run=_cmd_reconstruct)

    from vhgrasp.learning.scorer_names import PIPELINE_SCORERS

    for name, help_text in (("run", "the whole pipeline S1..S8 in one Drake simulation"),
                            ("demo", "`run` on configs/demo.yaml (the procedural can, one touch) with a replay and a figure")):
        run = commands.add_parser(name, help=help_text)
        _add_object_arguments(run)
        run.add_argument("--touches", type=int, choices=range(6), metavar="0..5",
                         help="exploration touches (0..5; default: the scenario's, 1)")
        run.add_argument("--scorer", choices=PIPELINE_SCORERS,
                         help="S6/S7: the network (paper), the network with its best few checked on the "
                              "estimate (vhgrasp.grasping.selection), or the baseline wrench-space score (default: "
                              "the scenario's, dnn)")
        run.add_argument("--checkpoint", type=path_argument,
                         help="scorer checkpoint (default: models/scorer/scorer.pt)")
        run.add_argument("--replay", type=path_argument, default=Path("out/demo.html") if name == "demo" else None,
                         help="write a self-contained HTML replay here")
        run.add_argument("--figure", type=path_argument, default=Path("out/demo.png") if name == "demo" else None,
                         help="write a PNG of the estimate, the touches and the best grasps with their ground "
                              "truth (the paper's Fig. 7) here")
        _add_live_arguments(run)
        run.set_defaults(run=_cmd_run)

    from apps.evaluate import add_evaluate_arguments
    from apps.generate import add_generate_arguments
    from apps.train import add_train_arguments

    generate = commands.add_parser("generate", help="training data: S1..S4 in simulation with ground-truth labels")
    add_generate_arguments(generate)
    _add_scenario_arguments(generate)
    generate.set_defaults(run=_cmd_generate)
    train = commands.add_parser("train", help="train the grasp scorer on generated data")
    add_train_arguments(train)
    _add_scenario_arguments(train)
    train.set_defaults(run=_cmd_train)
    average = commands.add_parser("average", help="a scorer whose weights are the mean of several checkpoints' "
                                  "(epochs of one run, or a model and its fine-tuned epochs)")
    average.add_argument("checkpoints", nargs="+", type=path_argument, help="scorer checkpoints (at least two)")
    average.add_argument("--out", type=path_argument, required=True, help="the averaged checkpoint")
    average.set_defaults(run=_cmd_average)
    evaluate = commands.add_parser("evaluate", help="the paper's evaluation: DNN against the baseline")
    add_evaluate_arguments(evaluate)
    _add_scenario_arguments(evaluate)
    evaluate.add_argument("--mode", choices=("fc", "lift"),
                          help="fc: ground-truth force closure of the selected grasp (the paper; default); "
                               "lift: the full closed loop in contact of the scenario's pipeline, success = "
                               "lifted and held")
    evaluate.add_argument("--resume", action="store_true",
                          help="go on from the unfinished evaluation in --out (its trials.partial.csv, made with "
                               "the same settings), making only the observations (fc) or runs (lift) it lacks")
    evaluate.set_defaults(run=_cmd_evaluate)

    objects = commands.add_parser("objects", help="list the available objects")
    objects.add_argument("--objects", type=path_argument, help="a mesh folder with index.csv")
    objects.add_argument("--training-shapes", action="store_true",
                         help="list the procedural training shapes instead (small balls, flat boxes, handles: "
                              "for `vhgrasp generate --names`)")
    objects.set_defaults(run=_cmd_objects)
    return parser


def _generate_interrupted(args) -> str:
    shards = len(list(Path(args.out).glob("shard_*.npz")))
    if not shards:
        return f"interrupted before a shard was finished; {args.out} holds no scenes yet"
    return f"interrupted; the finished shards ({shards}) are kept in {args.out}, the same command goes on from them"


def _train_interrupted(args) -> str:
    state = Path(args.out) / "last.pt"
    if not state.is_file():
        return f"interrupted in the first epoch; {args.out} holds no training state to resume from"
    return f"interrupted; the state of the last finished epoch is kept in {state}, go on with --resume"


def _evaluate_interrupted(args) -> str:
    from vhgrasp.evaluation.report import PARTIAL_TRIALS

    partial = _evaluation_out(args) / PARTIAL_TRIALS
    if not partial.is_file():
        return "interrupted before a trial was finished"
    return f"interrupted; the finished trials are kept in {partial}, go on with --resume"


def interrupted_line(args) -> str:
    """What an interrupted command says: what it kept and how to go on (the commands that
    write no partial results: that it was interrupted)."""
    lines = {"generate": _generate_interrupted, "train": _train_interrupted, "evaluate": _evaluate_interrupted}
    return lines[args.command](args) if args.command in lines else "interrupted"


# The errors a user can act on, as (module, class): they end with a message and exit code 2.
USER_ERRORS = (
    ("vhgrasp.scene.objects", "ObjectError"),
    ("vhgrasp.config", "ConfigError"),
    ("apps.world", "UnreachableError"),
    ("vhgrasp.perception.surface", "PerceptionError"),
    ("vhgrasp.perception.gpis", "GpisError"),
    ("vhgrasp.learning.dataset", "DatasetError"),
    ("vhgrasp.evaluation.evaluate", "EvaluationError"),
    ("vhgrasp.workers", "BackendError"),
    ("vhgrasp.learning.scorer", "CheckpointError"),
    ("vhgrasp.learning.train_data", "TrainingDataError"),
    ("vhgrasp.grasping.selection", "SelectionInputError"),
)


def user_errors() -> tuple[type[Exception], ...]:
    """The classes of USER_ERRORS whose modules are imported. Looked up when an error has
    happened instead of imported up front (apps.world is pydrake, vhgrasp.learning.train torch):
    an instance of a class whose module was never imported cannot have been raised."""
    return tuple(getattr(sys.modules[module], name) for module, name in USER_ERRORS if module in sys.modules)


def one_line(text: str) -> str:
    """A message as one line: its lines joined (some libraries' messages span several)."""
    return " ".join(part.strip() for part in str(text).splitlines() if part.strip())


def error_line(command: str, error) -> str:
    """The one line of a bad input: `vhgrasp CMD: what is wrong; what to do`, at most
    `vhgrasp.messages.MAX_MESSAGE` characters (`bounded`: the value abbreviated, the remedy
    kept), the command's help named where the message says nothing to do."""
    return bounded(error, prefix=f"vhgrasp {command}: ", fallback=f"see `vhgrasp {command} --help`")


@contextlib.contextmanager
def _one_line_warnings(command: str):
    """Warnings (e.g. a mesh that is not watertight) as one line each, `vhgrasp CMD: warning: ...`,
    instead of Python's two (the message and the line of code that warned), bounded as errors are."""
    previous = warnings.formatwarning
    warnings.formatwarning = lambda message, category, *_, **__: bounded(
        message, prefix=f"vhgrasp {command}: warning: ") + "\n"
    try:
        yield
    finally:
        warnings.formatwarning = previous


def main(argv: list[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as stop:  # --help (0) or a bad option (2, its one line already written)
        return stop.code if isinstance(stop.code, int) else 2
    with _one_line_warnings(args.command), sigterm_raises():
        try:
            return args.run(args)
        except INTERRUPTS as interrupt:
            print(bounded(interrupted_line(args), prefix=f"vhgrasp {args.command}: "), file=sys.stderr)
            return interrupt_exit_code(interrupt)
        except Exception as error:
            if not isinstance(error, user_errors()):
                raise
            print(error_line(args.command, error), file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
