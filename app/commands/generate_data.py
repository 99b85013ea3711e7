"""``rtff generate-data``: the command line of the synthetic dataset generator.

The generator itself is :mod:`app.synthetic_data` (imported when the command runs, so that the
``rtff`` command starts fast); the on-disk format is documented in :mod:`perception.datasets`.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.commands._arguments import (
    add_no_progress,
    add_workers,
    check_output_folder,
    count,
    index,
    non_negative,
    positive,
)

NAME = "generate-data"
ORDER = 70
HELP = "generate the synthetic depth-mesh dataset"
DESCRIPTION = (
    "Randomised manipulations of the simulated panel (pinned pinch-drags, compression, shearing, "
    "drops, one- and two-pad drags), each final state rendered through the camera, segmentation, "
    "point cloud and rasteriser; sharded, resumable, deterministic per seed, 80/10/10 split."
)
EXAMPLES = """\
rtff generate-data --out data/gat_default --samples 1000 --seed 0
rtff generate-data --out data/big --samples 20000 --workers 8 --resolution 256 \\
    --materials cotton_light cotton_heavy --material-widen 0.1 --scale-range 0.9 1.1
rtff generate-data --out data/tiny --samples 50 --test-size   # the tests' cheap configuration
rtff generate-data --out data/panels --random-panels 12 --samples 1800 --workers 2
rtff generate-data --out /shared/data/big --samples 60000 --executor ray --ray-address auto
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff generate-data``."""
    from app.config_files import add_config_arguments
    from app.executors import add_executor_arguments
    from perception.rasterize import DATASET_RESOLUTION
    from perception.template import DEFAULT_VERTEX_COUNT

    add_config_arguments(parser)
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset directory")
    parser.add_argument(
        "--samples", "--count", dest="count", type=count, help="count: samples (default: 1000)"
    )
    parser.add_argument("--seed", type=index, help="seed: dataset seed (default: 0)")
    add_workers(parser)
    add_executor_arguments(parser)
    parser.add_argument(
        "--shard-size",
        type=count,
        help="shard_size: samples per shard file (default: 100, 50 with --test-size)",
    )
    parser.add_argument(
        "--resolution",
        type=count,
        help=f"raster.resolution: depth image pixels per side (default: {DATASET_RESOLUTION}, "
        "32 with --test-size)",
    )
    parser.add_argument(
        "--materials",
        nargs="+",
        metavar="MATERIAL",
        help="presets or YAML files whose parameter ranges are sampled (default: the method's "
        "range of fabrics, 0.23-0.40 mm, 0.14-0.23 kg/m^2, 12.43-21.81 MPa)",
    )
    parser.add_argument(
        "--material-widen",
        type=non_negative,
        default=0.0,
        help="widen the --materials ranges by this fraction at each end",
    )
    parser.add_argument(
        "--scale-range",
        nargs=2,
        type=positive,
        metavar=("MIN", "MAX"),
        help="scale_range: uniform range of the panel scale (default: 0.95 1.05)",
    )
    parser.add_argument(
        "--manipulations",
        nargs="+",
        help="manipulations: the kinds to draw from (default: all of "
        "pinch_drag compress shear lift_drop two_hand_lift pad_drag two_pad_drag)",
    )
    parser.add_argument(
        "--template", type=Path, help="panel outline, .dxf or .json (default: the shipped panel)"
    )
    parser.add_argument(
        "--random-panels",
        type=count,
        metavar="K",
        help="instead of one panel, K garment-like outlines drawn at random "
        "(perception.random_outlines): --out becomes a folder of K datasets, one per panel, "
        "--samples split evenly between them (train on all with rtff train-gat --data DIR)",
    )
    parser.add_argument(
        "--panel-seed",
        type=index,
        default=0,
        help="--random-panels: the first outline's seed (the others follow it)",
    )
    parser.add_argument("--piece", help="the piece of an AAMA / ASTM pattern --template")
    parser.add_argument("--size", help="that piece's size")
    parser.add_argument(
        "--vertices",
        type=count,
        help=f"template_vertices: template vertices (default: {DEFAULT_VERTEX_COUNT})",
    )
    parser.add_argument(
        "--test-size",
        action="store_true",
        help="the cheap configuration of the tests (60-vertex panel, coarse physics, 32x32)",
    )
    add_no_progress(parser, "the progress bar")


SHORTCUTS = {
    "count": "count",
    "seed": "seed",
    "workers": "workers",
    "shard_size": "shard_size",
    "resolution": "raster.resolution",
    "scale_range": "scale_range",
    "manipulations": "manipulations",
    "vertices": "template_vertices",
}
"""Flag -> key of :class:`app.synthetic_data.GenerateDataConfig` it stands for."""


def config_from_arguments(args: argparse.Namespace):
    """The generation config of parsed ``rtff generate-data`` arguments.

    The defaults (or, with ``--test-size``, the tests' cheap configuration), then ``--config``,
    then the flags, then ``--set``.

    Returns:
        The :class:`app.synthetic_data.GenerateDataConfig` (the generator is imported here, not
        with this module, so that the ``rtff`` command starts fast).
    """
    from app.config_files import config_from_arguments as resolve
    from app.config_files import encode, flag_names, given_flags
    from app.synthetic_data import GenerateDataConfig, MaterialRanges

    base = GenerateDataConfig.test_size() if args.test_size else GenerateDataConfig()
    shortcuts = given_flags(args, SHORTCUTS)
    if args.materials:
        ranges = MaterialRanges.spanning(args.materials, args.material_widen)
        shortcuts.append(("materials", encode(ranges)))
    return resolve(
        args,
        shortcuts,
        root=GenerateDataConfig,
        packaged=None,
        base=base,
        flags=flag_names(SHORTCUTS),
    )


def run(args: argparse.Namespace) -> int:
    """Run ``rtff generate-data`` from parsed arguments; prints a summary line.

    An interrupt (Ctrl-C) cancels the outstanding samples and keeps the complete shards: the
    same command resumes.
    """
    from app.executors import executor_of_arguments
    from app.synthetic_data import generate_data
    from perception.template import TemplateMesh

    config = config_from_arguments(args)
    executor = executor_of_arguments(args, config.workers)
    check_output_folder("--out", args.out)
    if args.random_panels is not None:
        if args.template is not None:
            raise ValueError("--random-panels draws its own outlines: leave out --template")
        return _generate_random_panels(args, config, executor)
    template = None
    if args.template is not None:
        template = TemplateMesh.load(
            args.template, n_vertices=config.template_vertices, piece=args.piece, size=args.size
        )
    elif args.piece is not None or args.size is not None:
        raise ValueError("--piece and --size choose a piece of a pattern file: pass --template")
    try:
        summary = generate_data(
            args.out, config, template, progress=not args.no_progress, executor=executor
        )
    except KeyboardInterrupt:
        return _interrupted(args.out)
    _print_summary(summary)
    return 0


def _generate_random_panels(args: argparse.Namespace, config, executor) -> int:
    """``--random-panels K``: one dataset per drawn outline in ``out/<panel name>``.

    Panel ``k`` is :func:`perception.random_outlines.random_outline` of seed
    ``--panel-seed + k`` and its dataset has seed ``--seed + k``, so each panel's dataset is
    deterministic and a rerun resumes every one of them.
    """
    from dataclasses import replace

    from app.synthetic_data import generate_data
    from perception.random_outlines import random_outline
    from perception.template import TemplateMesh

    panels = args.random_panels
    per_panel = -(-config.count // panels)
    for k in range(panels):
        outline = random_outline(args.panel_seed + k)
        template = TemplateMesh.from_outline(outline, n_vertices=config.template_vertices)
        print(f"panel {k + 1}/{panels}: {template.name}", flush=True)
        panel_config = replace(config, count=per_panel, seed=config.seed + k)
        try:
            summary = generate_data(
                args.out / template.name,
                panel_config,
                template,
                progress=not args.no_progress,
                executor=executor,
            )
        except KeyboardInterrupt:
            return _interrupted(args.out)
        _print_summary(summary)
    return 0


def _interrupted(out: Path) -> int:
    print(
        f"rtff: interrupted; the complete shards stay in {out}: run the same command to resume",
        file=sys.stderr,
    )
    return 130


def _print_summary(summary) -> None:
    print(
        f"{summary.count} samples in {summary.root} ({summary.generated} made in "
        f"{summary.seconds:.1f} s, {summary.samples_per_second:.2f} samples/s; "
        f"{summary.bytes_per_1000_samples / 1e6:.1f} MB per 1,000 samples)"
    )
