"""`cugro dataset info|recover|export|import`: inspect, repair, convert and import MCAP dataset files."""

from __future__ import annotations

import argparse
import json
import math
import sys

NAME = "dataset"
HELP = ("inspect (info), finish a killed recording (recover), convert (export) MCAP dataset files, or make one from "
        "a robot's bag (import)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="what a dataset file holds (task, counts, dims, chunks, QoS, returns)")
    info.add_argument("files", nargs="+", metavar="FILE")
    info.add_argument("--json", action="store_true", help="print one JSON object per file")
    info.add_argument("--check", action="store_true", help="also read every transition (full validation)")
    rec = sub.add_parser("recover", help="write a finished copy of a file whose writer was killed "
                                         "(every complete chunk is kept; exit 1, nothing written, when no "
                                         "complete transition survives)")
    rec.add_argument("file", metavar="FILE")
    rec.add_argument("-o", "--output", help="output file (default: FILE with .recovered.mcap)")
    rec.add_argument("--in-place", action="store_true", help="replace FILE with the recovered file")
    rec.add_argument("--force", action="store_true", help="overwrite an existing output file")
    exp = sub.add_parser("export", help="read one task's files and write them as one .npz (no pickle) or as a "
                                        "Minari dataset")
    exp.add_argument("files", nargs="+", metavar="FILE")
    exp.add_argument("--format", choices=("npz", "minari"), default="npz",
                     help="npz (default): one .npz file; minari: a Minari dataset (minari 0.5.4, HDF5)")
    exp.add_argument("-o", "--output", required=True,
                     help="npz: the output .npz path; minari: the dataset id NAMESPACE/NAME-vN "
                          "(e.g. cugro/halfcheetah_vel-task000-v0)")
    exp.add_argument("--minari-root", metavar="DIR",
                     help="minari: the datasets root (default: $MINARI_DATASETS_PATH, else ~/.minari/datasets)")
    imp = sub.add_parser("import", help="a bag of a robot's standard topics (rosbag2 directory or .mcap) -> one "
                                        "dataset file, through a mapping file (docs/mapping.md)")
    imp.add_argument("bag", metavar="BAG", help="a rosbag2 bag directory or an .mcap file")
    imp.add_argument("--mapping", required=True, metavar="M", help="the mapping file (topics, fields, alignment)")
    imp.add_argument("--task-file", required=True, metavar="T",
                     help="a task file with one task; its dims must equal the mapping's (a robot family: "
                          "observation_size, action_low, action_high)")
    imp.add_argument("--out", required=True, metavar="FILE", help="the dataset file to write")
    imp.add_argument("--behavior-return", type=float, metavar="X",
                     help="the behaviour's return to record (default: the mean episode return of the data)")
    imp.add_argument("--random-return", type=float, metavar="X",
                     help="a uniform-random policy's return, if known (default: unknown; normalised scores read n/a)")
    imp.add_argument("--force", action="store_true", help="overwrite an existing output file")
    imp.add_argument("--json", action="store_true", help="print the report as one JSON object")


def run(args: argparse.Namespace) -> int:
    from cugro_ros.core.data.dataset import DatasetError

    errors: tuple[type[Exception], ...] = (DatasetError, FileExistsError, OSError)
    if args.action == "export" and args.format == "minari":
        from cugro_ros.core.data.minari_export import MinariExportError

        errors = (*errors, MinariExportError)
    if args.action == "import":
        from cugro_ros.core.bridge.bag_import import BagImportError
        from cugro_ros.core.bridge.mapping import MappingError
        from cugro_ros.core.bridge.reward import RewardFunctionError
        from cugro_ros.core.families.params import TaskSpecError

        errors = (*errors, BagImportError, MappingError, RewardFunctionError, TaskSpecError)
    try:
        return {"info": _info, "recover": _recover, "export": _export, "import": _import}[args.action](args)
    except errors as exc:
        print(f"cugro dataset {args.action}: {exc}", file=sys.stderr)
        return 1


def _fmt(value) -> str:
    return "n/a" if value is None or (isinstance(value, float) and math.isnan(value)) else f"{value:g}" \
        if isinstance(value, float) else str(value)


def _info(args: argparse.Namespace) -> int:
    from cugro_ros.core.data.dataset import DatasetError
    from cugro_ros.core.data.mcap_io import dataset_info, read_dataset

    status = 0
    for path in args.files:
        try:
            info = dataset_info(path)
            if args.check:
                ds = read_dataset(path)
                info["check"] = {"transitions": len(ds), "episodes": int(len(set(ds.episode.tolist()))),
                                 "seq_gaps": ds.metadata["per_file"][0]["seq_gaps"]}
        except DatasetError as exc:   # the reader's errors name the file; the rest get it here
            print(f"cugro dataset info: {exc}" if str(path) in str(exc) else f"cugro dataset info: {path}: {exc}",
                  file=sys.stderr)
            status = 1
            continue
        if args.json:
            print(json.dumps(info, sort_keys=True, default=str))
            continue
        task = info["metadata"].get("cugro_task", {})
        ds_meta = info["metadata"].get("cugro_dataset", {})
        spec = task.get("task_spec", {})
        print(f"{info['path']}")
        print(f"  task          {spec.get('family', '?')}[{spec.get('index', '?')}] {spec.get('params', {})} "
              f"({task.get('env_id') or 'no env: a robot'}, horizon {spec.get('horizon', '?')})")
        if spec.get("definition"):      # a family not built in: where it comes from
            print(f"  family        {spec['definition'].get('provided_by') or 'defined in the task file'}")
        print(f"  transitions   {info.get('transitions', 0)}  obs_dim {ds_meta.get('obs_dim', '?')}  "
              f"act_dim {ds_meta.get('act_dim', '?')}  episodes {ds_meta.get('episodes', '?')}")
        print(f"  returns       behavior {_fmt(ds_meta.get('behavior_return'))}  "
              f"random {_fmt(ds_meta.get('random_return'))}")
        print(f"  seq           {ds_meta.get('first_seq')}..{ds_meta.get('last_seq')}  "
              f"missing {ds_meta.get('seq_gaps', '?')}  rejected {ds_meta.get('rejected', '?')}"
              + ("  (recovered)" if ds_meta.get("recovered") else ""))
        per = info.get("bytes_per_transition")
        print(f"  file          {info['bytes']} bytes, {info['chunks']} chunks ({','.join(info['compression'])})"
              + (f", {per:.1f} bytes/transition" if per else "") + f", {_fmt(info['duration_s'])} s recorded")
        print(f"  writer        {info['library']} ({task.get('source', '?')})")
        for c in info["channels"]:
            q = c["qos"][0] if c["qos"] else {}
            print(f"  channel       {c['topic']} {c['type']} {c['messages']} msgs, "
                  f"{q.get('reliability', '?')}/{q.get('durability', '?')}")
        if "check" in info:
            print(f"  check         read {info['check']['transitions']} transitions: ok")
    return status


def _recover(args: argparse.Namespace) -> int:
    from cugro_ros.core.data.mcap_io import recover_file

    output = args.file if args.in_place else args.output
    report = recover_file(args.file, output, overwrite=args.force or args.in_place)
    print(f"{report.output}: kept {report.transitions} transitions from {report.chunks} complete chunks "
          f"({report.messages} messages)")
    if report.was_finished:
        print(f"  {report.source} was already finished; it was rewritten as it is")
    else:
        print(f"  {report.source}: {report.stopped_because}")
    return 0


def _export(args: argparse.Namespace) -> int:
    from cugro_ros.core.data.mcap_io import read_dataset
    from cugro_ros.core.data.npz import write_npz

    if args.format == "minari":
        return _export_minari(args)
    if args.minari_root is not None:
        print("cugro dataset export: --minari-root applies only to --format minari", file=sys.stderr)
        return 2
    ds = read_dataset(args.files)
    out = write_npz(ds, args.output)
    print(f"{out}: {len(ds)} transitions of {ds.spec.describe()} from {len(args.files)} file(s)")
    return 0


def _export_minari(args: argparse.Namespace) -> int:
    from cugro_ros.core.data.mcap_io import read_dataset
    from cugro_ros.core.data.minari_export import export_minari, validate_dataset_id

    validate_dataset_id(args.output)          # before reading the files: a typo fails at once
    ds = read_dataset(args.files)
    result = export_minari(ds, args.output, root=args.minari_root)
    for note in result.warnings:
        print(f"cugro dataset export: warning: {note}", file=sys.stderr)
    print(f"{result.path}: Minari dataset {result.dataset_id}: {result.transitions} transitions in "
          f"{result.episodes} episodes of {ds.spec.describe()} from {len(args.files)} file(s)"
          f"{f', {len(result.warnings)} incomplete episode(s) marked truncated' if result.warnings else ''}")
    return 0


def _import(args: argparse.Namespace) -> int:
    from cugro_ros.core.bridge.bag_import import import_bag
    from cugro_ros.core.bridge.mapping import load_mapping
    from cugro_ros.core.families.params import TaskSpecError
    from cugro_ros.core.task_sequence import load_task_file

    mapping = load_mapping(args.mapping)
    specs = load_task_file(args.task_file)
    if len(specs) != 1:
        raise TaskSpecError(f"task file '{args.task_file}' has {len(specs)} tasks; a bag is imported as one task's "
                            "dataset: give a task file with one task")
    report = import_bag(args.bag, mapping, specs[0], args.out, behavior_return=args.behavior_return,
                        random_return=args.random_return, overwrite=args.force)
    if args.json:
        print(json.dumps(report, sort_keys=True, default=str))
        return 0
    dropped = {k: v for k, v in report["dropped"].items() if v}
    print(f"{report['out']}: {report['transitions']} transitions in {report['episodes']} episodes of "
          f"{specs[0].describe()} from {report['bag']}")
    for topic, n in report["messages"].items():
        extra = [f"{report[key][topic]} {word}" for key, word in (("bad_messages", "bad"), ("late_messages", "late"))
                 if report[key][topic]]
        print(f"  read          {topic} {n} messages" + (f" ({', '.join(extra)})" if extra else ""))
    print(f"  steps         {report['steps']} actions, {report['transitions']} kept, "
          f"{sum(dropped.values())} dropped" + (f" ({', '.join(f'{k} {v}' for k, v in dropped.items())})"
                                                 if dropped else ""))
    print(f"  gaps          {report['gaps']} (actions more than {report['max_gap_s']:g} s apart)")
    if report["episode_ends"] or report["episode_ends_unattached"]:
        print(f"  episode ends  {report['episode_ends']} ending a step, {report['episode_ends_unattached']} with no "
              "step to end")
    print(f"  returns       behavior {_fmt(report['behavior_return'])}  random {_fmt(report['random_return'])}"
          + ("" if args.random_return is not None else " (unknown: --random-return sets it)"))
    if report["actions_outside_bounds"]:
        print(f"cugro dataset import: warning: {report['actions_outside_bounds']} actions lie outside the task's "
              "action bounds (action_low/action_high)", file=sys.stderr)
    return 0
