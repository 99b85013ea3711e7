"""The ``rtff`` command line."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

from perception.outline import UNIT_SCALE, OutlineError
from perception.template import DEFAULT_VERTEX_COUNT, TemplateMesh, default_panel_path


def _add_template_arguments(parser: argparse.ArgumentParser, outline_required: bool) -> None:
    if outline_required:
        parser.add_argument("outline", type=Path, help="panel outline, .dxf or .json")
    else:
        parser.add_argument(
            "--template",
            type=Path,
            default=default_panel_path(),
            help="panel outline, .dxf or .json (default: the shipped T-shirt front panel)",
        )
    parser.add_argument(
        "--vertices",
        type=int,
        default=DEFAULT_VERTEX_COUNT,
        help="number of mesh vertices (default: %(default)s)",
    )
    parser.add_argument(
        "--scale", type=float, default=1.0, help="uniform scale of the panel (default: 1.0)"
    )
    parser.add_argument(
        "--units", choices=sorted(UNIT_SCALE), help="units of the outline file, if it declares none"
    )
    parser.add_argument(
        "--keypoints",
        type=Path,
        help="keypoints JSON (default: <outline>.keypoints.json if present)",
    )
    parser.add_argument("--layer", help="DXF layer holding the outline (default: any layer)")


def _load_template(outline: Path, args: argparse.Namespace) -> TemplateMesh:
    return TemplateMesh.load(
        outline,
        n_vertices=args.vertices,
        scale=args.scale,
        units=args.units,
        keypoints_path=args.keypoints,
        layer=args.layer,
    )


def _cmd_template(args: argparse.Namespace) -> int:
    from perception.template_report import plot_template, summarise

    template = _load_template(args.outline, args)
    print(summarise(template))
    png = args.png or Path(f"{template.name}_template.png")
    print(f"picture        {plot_template(template, png)}")
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from perception.metrics_demo import run_metrics_demo

    template = _load_template(args.template, args)
    print(run_metrics_demo(template, seed=args.seed))
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from app.evaluation.command import run

    return run(args)


def _cmd_run(args: argparse.Namespace) -> int:
    from app.run_command import run

    return run(args)


def _cmd_config_show(args: argparse.Namespace) -> int:
    from app.config_files import config_from_arguments, dump
    from app.run_command import shortcut_overrides

    print(dump(config_from_arguments(args, shortcut_overrides(args))), end="")
    return 0


def _cmd_view_tree(args: argparse.Namespace) -> int:
    from app.config_files import config_from_arguments
    from app.view_tree import draw_tree

    config = config_from_arguments(args, [("tree.visual_servo", False)] if args.no_vs else [])
    drawing = draw_tree(args.out, config.tree, blackboard=args.blackboard)
    print(drawing.ascii)
    for kind, path in drawing.files.items():
        print(f"{kind:<4} {path}")
    if drawing.missing:
        print(drawing.missing)
    return 0


def _cmd_generate_data(args: argparse.Namespace) -> int:
    from app.generate_data import run_generate

    return run_generate(args)


def _cmd_show_data(args: argparse.Namespace) -> int:
    from app.show_data import run_show

    return run_show(args)


def _cmd_train_gat(args: argparse.Namespace) -> int:
    from app.train_gat import run_train

    return run_train(args)


def _cmd_eval_perception(args: argparse.Namespace) -> int:
    from app.eval_perception import run_eval

    return run_eval(args)


def _cmd_expert_trials(args: argparse.Namespace) -> int:
    from app.expert_trials import run

    return run(args)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``rtff`` command."""
    parser = argparse.ArgumentParser(
        prog="rtff", description="Random-to-Target Fabric Flattening with a dual-arm robot."
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    template = commands.add_parser(
        "template",
        help="mesh a panel outline and report it",
        description="Build a template mesh from a CAD "
        "outline, print its statistics and keypoints, and draw it to a PNG.",
    )
    _add_template_arguments(template, outline_required=True)
    template.add_argument(
        "--png", type=Path, help="where to write the picture (default: <name>_template.png)"
    )
    template.set_defaults(handler=_cmd_template)

    demo = commands.add_parser(
        "demo",
        help="template and alignment-metrics demo",
        description="Mesh the panel, place a random flat target, perturb a copy with a rigid "
        "offset and a wrinkle, and print every alignment metric between the two.",
    )
    _add_template_arguments(demo, outline_required=False)
    demo.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    demo.set_defaults(handler=_cmd_demo)

    from app.evaluation.command import add_arguments as add_evaluate_arguments

    evaluate = commands.add_parser(
        "evaluate",
        help="run the method's evaluation protocol and write a report",
        description="20 seeded targets x (4 neckline orientations x 5 wrinkle seeds) per variant; "
        "writes results.md/.csv/.json, per-trial JSON and plots to --out.",
    )
    add_evaluate_arguments(evaluate)
    evaluate.set_defaults(handler=_cmd_evaluate)

    from app.run_command import add_arguments as add_run_arguments

    run = commands.add_parser(
        "run",
        help="run one RTFF episode in simulation",
        description="Random wrinkled start, random (or given) target, estimator, coarse policy and "
        "the behaviour tree at 20 Hz of sim time until Done, a safety stop or the timeout; prints "
        "a progress line and a summary, writes a rerun recording.",
    )
    add_run_arguments(run)
    run.set_defaults(handler=_cmd_run)

    view_tree = commands.add_parser(
        "view-tree",
        help="draw the behaviour tree (ASCII, dot, SVG/PNG with Graphviz)",
        description="Draw the RTFF behaviour tree without any robot or model.",
    )
    view_tree.add_argument(
        "--out", type=Path, default=Path("outputs/tree"), help="folder (default: outputs/tree)"
    )
    view_tree.add_argument("--no-vs", action="store_true", help="the w/o VS variant")
    view_tree.add_argument(
        "--blackboard", action="store_true", help="draw the blackboard keys each node uses"
    )
    from app.config_files import add_config_arguments

    add_config_arguments(view_tree)
    view_tree.set_defaults(handler=_cmd_view_tree)

    config = commands.add_parser(
        "config",
        help="show the resolved config tree",
        description="Work with the config tree every command is built from.",
    )
    config_commands = config.add_subparsers(dest="config_command", required=True, metavar="ACTION")
    show = config_commands.add_parser(
        "show",
        help="print the resolved config (file, shortcut flags and --set overrides) as YAML",
        description="Print the config a run would use: the file of --config (default: the "
        "packaged default.yaml), then the shortcut flags of rtff run, then --set overrides.",
    )
    add_run_arguments(show)
    show.set_defaults(handler=_cmd_config_show)

    from app.generate_data import add_generate_arguments
    from app.show_data import add_show_arguments

    generate_data = commands.add_parser(
        "generate-data",
        help="generate the synthetic depth-mesh dataset",
        description="Randomised manipulations of the simulated panel (pinned pinch-drags, "
        "compression, shearing, drops, one- and two-pad drags), each final state rendered "
        "through the camera, segmentation, point cloud and rasteriser; sharded, resumable, "
        "deterministic per seed, 80/10/10 split.",
    )
    add_generate_arguments(generate_data)
    generate_data.set_defaults(handler=_cmd_generate_data)

    show_data = commands.add_parser(
        "show-data",
        help="draw a contact sheet of a dataset",
        description="Write a PNG of samples: depth, fabric mask and the true mesh over the depth.",
    )
    add_show_arguments(show_data)
    show_data.set_defaults(handler=_cmd_show_data)

    from app.gat_cli import add_eval_arguments, add_train_arguments

    train_gat = commands.add_parser(
        "train-gat",
        help="train the MeshGAT mesh predictor on a generated dataset",
        description="L_Vtx + λ_k L_Key + λ_c L_Cham with the dataset's augmentations, "
        "validation every epoch, best/last safetensors checkpoints, a model card, resume.",
    )
    add_train_arguments(train_gat)
    train_gat.set_defaults(handler=_cmd_train_gat)

    eval_perception = commands.add_parser(
        "eval-perception",
        help="MVE/MKE under occlusion and Chamfer before/after refinement on the test split",
        description="Evaluate a MeshGAT checkpoint on the held-out test split at controlled "
        "occlusion levels; writes a table, JSON and a plot.",
    )
    add_eval_arguments(eval_perception)
    eval_perception.set_defaults(handler=_cmd_eval_perception)

    from app.expert_trials import add_arguments as add_expert_trials_arguments

    expert_trials = commands.add_parser(
        "expert-trials",
        help="the scripted expert alone on the 20-episode protocol (issue 5's acceptance)",
        description="4 neckline orientations x 5 wrinkle seeds with 20 pre-sampled targets: "
        "oracle estimate -> scripted expert -> dual-arm controller -> simulator at 20 Hz; prints "
        "when each episode first reaches the handoff condition (Φ >= 0.95, ‖ē‖ <= 0.05 m).",
    )
    add_expert_trials_arguments(expert_trials)
    expert_trials.set_defaults(handler=_cmd_expert_trials)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rtff`` console script."""
    from app.plugins import PluginError

    args = build_parser().parse_args(argv)
    try:
        return args.handler(args)
    except (OutlineError, FileNotFoundError, ValueError, PluginError) as error:
        print(f"rtff: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
