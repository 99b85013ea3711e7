"""``rtff template``: mesh a panel outline, print its statistics and keypoints, draw it to a PNG.

The panel flags (:func:`add_panel_arguments`) are shared with ``rtff demo``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from perception.template import TemplateMesh

from app.commands._arguments import check_output_file, count, positive

NAME = "template"
ORDER = 10
HELP = "mesh a panel outline and report it"
DESCRIPTION = (
    "Build a template mesh from a CAD outline, print its statistics and keypoints, and draw it "
    "to a PNG."
)


def add_panel_arguments(parser: argparse.ArgumentParser, outline_required: bool) -> None:
    """The flags that choose and mesh a panel: the outline, vertex count, scale, units, ...

    Args:
        parser: the command's parser.
        outline_required: the outline is a positional argument (else ``--template``, default the
            shipped T-shirt front panel).
    """
    from perception.outline import UNIT_SCALE
    from perception.template import DEFAULT_VERTEX_COUNT, default_panel_path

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
        type=count,
        default=DEFAULT_VERTEX_COUNT,
        help="number of mesh vertices (default: %(default)s)",
    )
    parser.add_argument(
        "--scale", type=positive, default=1.0, help="uniform scale of the panel (default: 1.0)"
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


def load_panel(outline: Path, args: argparse.Namespace) -> TemplateMesh:
    """The template mesh of ``outline`` with the flags of :func:`add_panel_arguments`."""
    from perception.template import TemplateMesh

    return TemplateMesh.load(
        outline,
        n_vertices=args.vertices,
        scale=args.scale,
        units=args.units,
        keypoints_path=args.keypoints,
        layer=args.layer,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff template``."""
    add_panel_arguments(parser, outline_required=True)
    parser.add_argument(
        "--png", type=Path, help="where to write the picture (default: <name>_template.png)"
    )


def run(args: argparse.Namespace) -> int:
    """Mesh the outline, print the summary and write the picture."""
    from perception.template_report import plot_template, summarise

    if args.png is not None:
        check_output_file("--png", args.png)
    template = load_panel(args.outline, args)
    print(summarise(template))
    png = args.png or Path(f"{template.name}_template.png")
    print(f"picture        {plot_template(template, png)}")
    return 0
