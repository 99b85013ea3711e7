"""``rtff view-tree``: draw the RTFF behaviour tree without any robot or model.

The tree is built with :func:`behaviors.tree.create_root` only (no ``setup``), so this works on
any machine. It always writes the Graphviz source (``.dot``) and an ASCII drawing (``.txt``);
SVG and PNG need Graphviz's ``dot`` program and are skipped, with a message saying so, when it is
not installed.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass
from pathlib import Path

import py_trees

from behaviors.config import TreeConfig
from behaviors.tree import create_root

IMAGE_FORMATS = ("svg", "png")


@dataclass(frozen=True)
class TreeDrawing:
    """What :func:`draw_tree` wrote.

    Attributes:
        ascii: the ASCII drawing.
        files: the files written, by kind (``txt``, ``dot`` and those of ``IMAGE_FORMATS``
            rendered).
        missing: a message when images were skipped, else ''.
    """

    ascii: str
    files: dict[str, Path]
    missing: str


def draw_tree(
    output_dir: Path,
    config: TreeConfig | None = None,
    name: str = "rtff_tree",
    blackboard: bool = False,
) -> TreeDrawing:
    """Write the tree as ASCII, dot and (with Graphviz installed) SVG and PNG.

    Args:
        output_dir: folder for the files (created if needed).
        config: the tree's configuration (e.g. ``TreeConfig(visual_servo=False)`` for w/o VS).
        name: stem of the file names.
        blackboard: also draw the blackboard keys each node reads and writes.

    Returns:
        The drawing and the paths written.
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    py_trees.blackboard.Blackboard.clear()
    root = create_root(config)
    text = py_trees.display.ascii_tree(root)
    files = {"txt": output_dir / f"{name}.txt", "dot": output_dir / f"{name}.dot"}
    files["txt"].write_text(text + "\n", encoding="utf-8")
    graph = py_trees.display.dot_tree(root, with_blackboard_variables=blackboard)
    graph.write(str(files["dot"]), format="raw")
    missing = ""
    if shutil.which("dot") is None:
        missing = (
            "Graphviz 'dot' is not installed, so no SVG/PNG was rendered; install graphviz "
            f"(e.g. apt-get install graphviz) or render {files['dot']} elsewhere."
        )
    else:
        for image_format in IMAGE_FORMATS:
            path = output_dir / f"{name}.{image_format}"
            graph.write(str(path), format=image_format)
            files[image_format] = path
    return TreeDrawing(text, files, missing)


def live_snapshot(root: py_trees.behaviour.Behaviour) -> str:
    """ASCII snapshot of a ticking tree with each node's status and the active branch marked."""
    return py_trees.display.ascii_tree(root, show_status=True)
