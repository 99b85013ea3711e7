"""``rtff template``: mesh a panel outline, print its statistics and keypoints, draw it to a PNG.

Garment CAD files (AAMA / ASTM DXF) hold many pieces in many sizes: ``--list`` prints them and
``--piece`` / ``--size`` choose one. ``--mesh`` writes the template mesh for MeshLab or Blender.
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
    "Build a template mesh from a CAD outline (a DXF or JSON outline, or one piece of an AAMA / "
    "ASTM garment pattern), print its statistics and keypoints, draw it to a PNG and optionally "
    "write it as a mesh file."
)
EXAMPLES = """\
rtff template perception/data/tshirt_front_panel.dxf --vertices 300 --png panel.png
rtff template pattern.dxf --list                        # the pieces and sizes of a pattern file
rtff template pattern.dxf --piece FRONT --size M --mesh front.obj
rtff template outline.dxf --units mm --scale 0.8
"""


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
        "--vertices", type=count, default=DEFAULT_VERTEX_COUNT, help="number of mesh vertices"
    )
    parser.add_argument("--scale", type=positive, default=1.0, help="uniform scale of the panel")
    parser.add_argument(
        "--units", choices=sorted(UNIT_SCALE), help="units of the outline file, if it declares none"
    )
    parser.add_argument(
        "--keypoints",
        type=Path,
        help="keypoints JSON (default: <outline>.keypoints.json if present)",
    )
    parser.add_argument("--layer", help="DXF layer holding the outline (default: any layer)")
    parser.add_argument(
        "--piece", help="AAMA / ASTM pattern files: the piece's name (see --list of rtff template)"
    )
    parser.add_argument("--size", help="AAMA / ASTM pattern files: the piece's size")
    parser.add_argument(
        "--no-unfold",
        dest="unfold",
        action="store_false",
        help="keep a piece cut on the fold as the half the file draws (default: mirror it into "
        "the whole panel)",
    )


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
        piece=args.piece,
        size=args.size,
        unfold=args.unfold,
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``rtff template``."""
    add_panel_arguments(parser, outline_required=True)
    parser.add_argument(
        "--list",
        action="store_true",
        help="print every piece of an AAMA / ASTM pattern file with its sizes and stop",
    )
    parser.add_argument(
        "--png",
        type=Path,
        metavar="PATH",
        help="the picture to write (default: <name>_template.png)",
    )
    parser.add_argument(
        "--mesh",
        type=Path,
        metavar="PATH",
        help="also write the template mesh (.ply, .obj or .stl) with a <stem>.template.json "
        "sidecar of its keypoints",
    )


def run(args: argparse.Namespace) -> int:
    """List the pieces, or mesh the outline, print the summary and write the picture."""
    from perception.template_report import plot_template, summarise

    if args.list:
        print(list_pieces(args.outline, args.units))
        return 0
    for flag, path in (("--png", args.png), ("--mesh", args.mesh)):
        if path is not None:
            check_output_file(flag, path)
    template = load_panel(args.outline, args)
    print(summarise(template))
    piece = chosen_piece(args)
    if piece is not None:
        print(piece)
    png = args.png or Path(f"{template.name}_template.png")
    print(f"picture        {plot_template(template, png)}")
    if args.mesh is not None:
        from perception.mesh_io import write_template_mesh

        mesh, sidecar = write_template_mesh(template, args.mesh)
        print(f"mesh           {mesh} (keypoints in {sidecar})")
    return 0


def list_pieces(path: Path, units: str | None) -> str:
    """A table of every piece of an AAMA / ASTM pattern file: sizes, area, bounding box, ...

    Raises:
        OutlineError: the file is no pattern file, or cannot be read.
    """
    from perception.outline import OutlineError
    from perception.pattern_pieces import read_pattern

    if path.suffix.lower() != ".dxf":
        raise OutlineError(path, "--list lists the pieces of AAMA / ASTM pattern files (.dxf)")
    pieces = read_pattern(path, units=units)
    lines = [
        f"{path}: {len(pieces)} piece(s)",
        f"{'piece':<16} {'size':<6} {'area m^2':>9} {'bounding box mm':>17} "
        f"{'fold':>5} {'grain':>6} {'notches':>8} {'drills':>7} {'gap mm':>7}",
    ]
    for piece in pieces:
        x0, y0, x1, y1 = piece.bounds
        box = f"{1000 * (x1 - x0):.0f} x {1000 * (y1 - y0):.0f}"
        lines.append(
            f"{piece.name:<16} {piece.size or '-':<6} {piece.area:>9.4f} {box:>17} "
            f"{'yes' if piece.mirror is not None else 'no':>5} "
            f"{'yes' if piece.grain is not None else 'no':>6} "
            f"{len(piece.notches):>8} {len(piece.drill_holes):>7} {1000 * piece.gap_m:>7.2f}"
        )
    return "\n".join(lines)


def chosen_piece(args: argparse.Namespace) -> str | None:
    """A line on the pattern piece that was meshed, or None for a plain outline."""
    from perception.pattern_pieces import pieces_in, select_piece

    pieces = pieces_in(args.outline, args.units) if args.outline.suffix.lower() == ".dxf" else []
    if not pieces:
        return None
    piece = select_piece(pieces, args.piece, args.size)
    fold = "unfolded" if piece.mirror is not None and args.unfold else "as drawn"
    shown = piece.unfolded() if args.unfold else piece
    return (
        f"piece          {piece.label}: {fold}, "
        f"grain {'up' if piece.grain is not None else 'none (drawing axes)'}, "
        f"{len(shown.notches)} notches, {len(shown.drill_holes)} drill holes, "
        f"largest gap bridged {1000 * piece.gap_m:.2f} mm"
    )
