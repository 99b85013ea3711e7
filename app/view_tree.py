"""Drawings of the RTFF behaviour tree: the graph of ``rtff view-tree`` and a ticking tree's text.

:func:`draw_tree` builds the tree with :func:`behaviors.tree.create_root` only (no ``setup``), so
it works on any machine. It writes a text drawing (``.txt``) and the Graphviz source (``.dot``)
always, SVG and PNG when Graphviz's ``dot`` program is installed. The graph is built here rather
than by ``py_trees.display.dot_tree``: every node is its own graph node (a repeated guard such
as ``IsFabricFlat`` keeps its plain name), the ``Safety`` guard's condition is drawn with the
limits it checks, each guard shows its thresholds as the tree was built with them, and a legend
explains the shapes and colours. The font is DejaVu Sans, which has every glyph the labels use
(Φ, ‖ē‖, ≥).

:class:`LiveSnapshot` is the text of one tick for ``rtff run --show-tree`` and the recording:
the status of each node ticked on that tick, and no status or feedback for the others.
"""

from __future__ import annotations

import html
import math
import re
import shutil
import textwrap
from collections.abc import Iterator
from dataclasses import dataclass, replace
from functools import singledispatch
from pathlib import Path

import py_trees
import pydot
from py_trees.common import Status

from behaviors.actions.grasp_for_handoff import GraspForHandoff
from behaviors.actions.run_coarse_policy import RunCoarsePolicy
from behaviors.actions.servo_to_target import ServoToTarget
from behaviors.actions.stop_and_lift import StopAndLift
from behaviors.conditions.has_converged import HasConverged
from behaviors.conditions.has_time_elapsed import HasTimeElapsed
from behaviors.conditions.hysteresis_guard import HysteresisGuard
from behaviors.conditions.is_safety_stop_required import IsSafetyStopRequired
from behaviors.config import TreeConfig
from behaviors.tree import create_root

Behaviour = py_trees.behaviour.Behaviour

IMAGE_FORMATS = ("svg", "png")
FONT = "DejaVu Sans"
KEY_FONT = "DejaVu Sans Mono"
LABEL_WIDTH = 44  # characters of a line in a graph node
STATUS_MARKS = {Status.SUCCESS: "✓", Status.FAILURE: "✗", Status.RUNNING: "▶"}
NOT_TICKED = "·"
STATUS_LEGEND = "✓ success   ✗ failure   ▶ running   · not ticked this tick"


@dataclass(frozen=True)
class Kind:
    """How one kind of node is named and drawn.

    Attributes:
        name: the kind in words, as the text drawings show it.
        shape: the Graphviz shape.
        fill: the Graphviz fill colour.
        style: the Graphviz style.
        peripheries: the number of outlines (2 marks a composite with memory).
        meaning: what the kind does, for the legend.
    """

    name: str
    shape: str
    fill: str
    style: str = "filled"
    peripheries: int = 1
    meaning: str = ""


PARALLEL = Kind("parallel", "parallelogram", "gold", meaning="ticks every child on every tick")
SELECTOR = Kind(
    "selector",
    "octagon",
    "cyan",
    meaning="the first child (top to bottom) that does not fail; all re-checked every tick",
)
SEQUENCE = Kind("sequence", "box", "orange", meaning="its children in order until one fails")
SEQUENCE_MEMORY = Kind(
    "sequence with memory",
    "box",
    "orange",
    peripheries=2,
    meaning="like a sequence, but resumes at the child that was running",
)
GUARD = Kind(
    "guard", "house", "plum", meaning="ticks its child while its condition is true, else fails"
)
CONDITION = Kind("condition", "ellipse", "palegreen", meaning="a check: success or failure")
ACTION = Kind("action", "box", "lightgray", "rounded,filled", meaning="acts: usually running")
GUARD_CONDITION = Kind(
    "guard condition",
    "note",
    "lightyellow",
    "dashed,filled",
    meaning="called by its guard on every tick (not a node of the tree)",
)
LEGEND = (PARALLEL, SELECTOR, SEQUENCE, SEQUENCE_MEMORY, GUARD, GUARD_CONDITION, CONDITION, ACTION)


def kind_of(node: Behaviour) -> Kind:
    """The kind of ``node``; a leaf under ``behaviors.conditions`` is a condition."""
    if isinstance(node, py_trees.composites.Parallel):
        return PARALLEL
    if isinstance(node, py_trees.composites.Selector):
        return SELECTOR
    if isinstance(node, py_trees.composites.Sequence):
        return SEQUENCE_MEMORY if node.memory else SEQUENCE
    if isinstance(node, py_trees.decorators.EternalGuard):
        return GUARD
    if isinstance(node, py_trees.decorators.Decorator):
        return replace(GUARD, name=_words(type(node).__name__), meaning="")
    if type(node).__module__.startswith("behaviors.conditions"):
        return CONDITION
    return ACTION


def _words(camel_case: str) -> str:
    """``SuccessOnAll`` -> ``success on all``."""
    return re.sub(r"(?<!^)(?=[A-Z])", " ", camel_case).lower()


def _number(value: float, unit: str = "") -> str:
    return f"{value:.4g}{unit}"


def _degrees(radians: float) -> str:
    return f"{math.degrees(radians):.3g}°"


@singledispatch
def details(node: object) -> list[str]:
    """What ``node`` checks or is limited by, as configured: one phrase each."""
    return []


@details.register
def _(node: py_trees.composites.Parallel) -> list[str]:
    policy = _words(type(node.policy).__name__)
    synchronised = "synchronised" if getattr(node.policy, "synchronise", False) else ""
    return [", ".join(part for part in (policy, synchronised) if part)]


@details.register
def _(node: py_trees.decorators.EternalGuard) -> list[str]:
    return [f"runs {node.decorated.name} while {condition_name(node.condition)}"]


@details.register
def _(node: HysteresisGuard) -> list[str]:
    h, quantity, unit = node.hysteresis, node.QUANTITY, node.UNIT
    relation, off = ("≥", "below") if h.above else ("≤", "above")
    return [
        f"on at {quantity} {relation} {_number(h.enter, unit)}",
        f"off {off} {_number(h.leave, unit)}",
    ]


@details.register
def _(node: HasConverged) -> list[str]:
    cfg = node.monitor.config
    return [
        f"‖ē‖ ≤ {_number(cfg.error_m.enter, ' m')} and |θ| ≤ {_degrees(cfg.angle_rad.enter)} "
        f"for {cfg.hold_estimates} fresh estimates in a row",
        f"or stalled within {_number(cfg.stall_error_m, ' m')} and {_degrees(cfg.stall_angle_rad)} "
        f"(< {_number(cfg.min_progress_m, ' m')} progress in {cfg.stall_estimates} estimates)",
        f"off above {_number(cfg.error_m.leave, ' m')} or {_degrees(cfg.angle_rad.leave)}",
    ]


@details.register
def _(node: HasTimeElapsed) -> list[str]:
    return [f"succeeds after {_number(node.duration_s, ' s')}"]


@details.register
def _(condition: IsSafetyStopRequired) -> list[str]:
    cfg = condition.config
    return [
        "stop (latched) on: e-stop, hardware fault",
        f"pad force > {_number(cfg.max_force_n, ' N')}",
        f"arm state older than {_number(cfg.max_arm_age_s, ' s')}",
        f"camera frame older than {_number(cfg.max_frame_age_s, ' s')}",
        f"image unchanged for {_number(cfg.max_frozen_frame_s, ' s')}",
        f"estimate non-finite or older than {_number(cfg.max_estimate_age_s, ' s')}",
        f"no estimate {_number(cfg.estimate_grace_s, ' s')} after start",
    ]


@details.register
def _(node: StopAndLift) -> list[str]:
    cfg = node.config
    return [
        f"lifts until both F_z < {_number(cfg.lifted_force_n, ' N')}, "
        f"for at most {_number(cfg.lift_timeout_s, ' s')}",
    ]


@details.register
def _(node: ServoToTarget) -> list[str]:
    if node.max_occlusion is None:
        return []
    return [f"holds while occlusion > {node.max_occlusion:.0%}"]


@details.register
def _(node: RunCoarsePolicy) -> list[str]:
    return [f"holds while the estimate is older than {_number(node.max_estimate_age_s, ' s')}"]


@details.register
def _(node: GraspForHandoff) -> list[str]:
    cfg = node.handoff
    return [
        f"at most {cfg.max_attempts} attempts, each ≤ {_number(cfg.attempt_timeout_s, ' s')} "
        f"and ≤ {_number(cfg.no_progress_s, ' s')} without progress",
        f"gives up after {_number(cfg.max_total_s, ' s')} in all, "
        f"then pauses {_number(cfg.pause_s, ' s')}",
    ]


def condition_name(condition: object) -> str:
    """The name of a guard's condition (a function's name or a callable's class)."""
    return getattr(condition, "__name__", type(condition).__name__)


def _guard_condition(node: Behaviour) -> object | None:
    return node.condition if isinstance(node, py_trees.decorators.EternalGuard) else None


@dataclass(frozen=True)
class BlackboardUse:
    """The blackboard keys a node (or a guard's condition) reads and writes.

    Attributes:
        reads: keys it only reads, sorted.
        writes: keys it writes, sorted.
    """

    reads: tuple[str, ...]
    writes: tuple[str, ...]


def blackboard_use(clients: list[py_trees.blackboard.Client]) -> BlackboardUse:
    """The keys ``clients`` registered, reads and writes."""
    writes = set().union(*(client.write | client.exclusive for client in clients))
    reads = set().union(*(client.read for client in clients)) - writes
    return BlackboardUse(tuple(sorted(reads)), tuple(sorted(writes)))


def _clients(item: object) -> list[py_trees.blackboard.Client]:
    if isinstance(item, Behaviour):
        return list(item.blackboards)
    client = getattr(item, "blackboard", None)
    return [client] if isinstance(client, py_trees.blackboard.Client) else []


def _preorder(root: Behaviour) -> Iterator[Behaviour]:
    yield root
    for child in root.children:
        yield from _preorder(child)


def tree_text(root: Behaviour, visited: dict | None = None) -> str:
    """The tree as indented text, one node a line with its kind.

    Args:
        root: the tree's root.
        visited: this tick's statuses by node id (a ``SnapshotVisitor``'s ``visited``): each
            line starts with its status mark, and a ticked node shows its feedback message.
            None draws the tree as built, each node with what it checks or is limited by.

    Returns:
        The text, headed by the status legend when ``visited`` is given.
    """
    lines = [STATUS_LEGEND] if visited is not None else []

    def line(node: Behaviour) -> str:
        kind = kind_of(node).name
        condition = _guard_condition(node)
        if condition is not None:
            kind = f"{kind}: {condition_name(condition)}"
        if visited is None:
            notes = details(node) + ([] if condition is None else details(condition))
            return f"{node.name} ({kind})" + (f" — {'; '.join(notes)}" if notes else "")
        if node.id not in visited:
            return f"{NOT_TICKED} {node.name} ({kind})"
        message = f" — {node.feedback_message}" if node.feedback_message else ""
        return f"{STATUS_MARKS.get(visited[node.id], NOT_TICKED)} {node.name} ({kind}){message}"

    def walk(node: Behaviour, prefix: str) -> None:
        for index, child in enumerate(node.children):
            last = index == len(node.children) - 1
            lines.append(f"{prefix}{'└── ' if last else '├── '}{line(child)}")
            walk(child, prefix + ("    " if last else "│   "))

    lines.append(line(root))
    walk(root, "")
    return "\n".join(lines)


class LiveSnapshot:
    """The text of a ticking tree's latest tick, from a ``SnapshotVisitor`` on the tree.

    Args:
        tree: the tree; the visitor is added to its visitors, so it sees every later tick.
    """

    def __init__(self, tree: py_trees.trees.BehaviourTree) -> None:
        self.root = tree.root
        self.visitor = py_trees.visitors.SnapshotVisitor()
        tree.visitors.append(self.visitor)

    def text(self) -> str:
        """This tick's text (see :func:`tree_text`); every node unticked before the first tick."""
        return tree_text(self.root, self.visitor.visited)


def _label(title: str, kind: str, notes: list[str], use: BlackboardUse | None) -> str:
    """An HTML-like Graphviz label: the name, the kind, the notes, then the keys, left-aligned."""

    def row(text: str, size: int, colour: str = "black") -> str:
        font = f'<font point-size="{size}" color="{colour}">{text}</font>'
        return f'<tr><td align="left">{font}</td></tr>'

    rows = [row(f"<b>{html.escape(title)}</b>", 11)]
    rows += [row(html.escape(kind), 9, "gray25")] if kind else []
    wrap = textwrap.TextWrapper(LABEL_WIDTH, subsequent_indent="\u00a0" * 3)
    for note in notes:
        note = re.sub(r"(?<=\d) (?=[A-Za-z°%]+\b)", "\u00a0", note)  # keep "2 s" on one line
        rows += [row(html.escape(line), 10) for line in wrap.wrap(note)]
    for verb, names in (("reads", use.reads), ("writes", use.writes)) if use else ():
        for index, name in enumerate(names):
            line = f"{verb if index == 0 else '':<7}{html.escape(name)}".replace(" ", "\u00a0")
            rows.append(row(f'<font face="{KEY_FONT}">{line}</font>', 9, "navy"))
    table = '<table border="0" cellborder="0" cellspacing="0" cellpadding="1">'
    return f"<{table}{''.join(rows)}</table>>"


def _graph_node(name: str, kind: Kind, label: str) -> pydot.Node:
    return pydot.Node(
        name,
        label=label,
        shape=kind.shape,
        style=kind.style,
        fillcolor=kind.fill,
        peripheries=kind.peripheries,
    )


def _legend() -> pydot.Cluster:
    legend = pydot.Cluster("legend", label="Legend", fontsize=12, style="rounded", color="gray50")
    names = [f"legend{index}" for index in range(len(LEGEND))]
    for name, kind in zip(names, LEGEND, strict=True):
        label = _label(kind.name, "", [kind.meaning], None)
        legend.add_node(_graph_node(name, kind, label))
    for upper, lower in zip(names, names[1:], strict=False):
        legend.add_edge(pydot.Edge(upper, lower, style="invis"))
    legend.add_node(
        pydot.Node(
            "legend_edges",
            shape="plaintext",
            label=_label(
                "edges",
                "",
                [
                    "solid: parent to child",
                    "children in priority order, top first",
                    "dashed: a guard to its condition",
                    "thresholds as configured",
                    "hysteresis: on at enter, off past leave",
                ],
                None,
            ),
        )
    )
    legend.add_edge(pydot.Edge(names[-1], "legend_edges", style="invis"))
    return legend


def tree_graph(root: Behaviour, blackboard: bool = False) -> pydot.Dot:
    """The tree as a Graphviz graph with a legend.

    Args:
        root: the tree's root.
        blackboard: list in each node the blackboard keys it reads and writes.

    Returns:
        The graph; every node is named by its position in the tree, labelled with its name.
    """
    graph = pydot.Dot("rtff_tree", graph_type="digraph", ordering="out", rankdir="LR")
    graph.set_graph_defaults(fontname=FONT, nodesep="0.25", ranksep="0.5")
    graph.set_node_defaults(fontname=FONT, fontsize=11, margin="0.12,0.06")
    graph.set_edge_defaults(fontname=FONT, fontsize=10, color="gray30")
    tree = pydot.Subgraph("tree")
    names = {node.id: f"n{index}" for index, node in enumerate(_preorder(root))}
    for node in _preorder(root):
        kind = kind_of(node)
        use = blackboard_use(_clients(node)) if blackboard else None
        tree.add_node(
            _graph_node(names[node.id], kind, _label(node.name, kind.name, details(node), use))
        )
        condition = _guard_condition(node)
        if condition is not None:
            guard = f"{names[node.id]}_condition"
            use = blackboard_use(_clients(condition)) if blackboard else None
            notes = details(condition)
            label = _label(condition_name(condition), GUARD_CONDITION.name, notes, use)
            tree.add_node(_graph_node(guard, GUARD_CONDITION, label))
            tree.add_edge(pydot.Edge(names[node.id], guard, style="dashed", label=" guard"))
        for child in node.children:
            tree.add_edge(pydot.Edge(names[node.id], names[child.id]))
    graph.add_subgraph(tree)
    graph.add_subgraph(_legend())
    return graph


@dataclass(frozen=True)
class TreeDrawing:
    """What :func:`draw_tree` wrote.

    Attributes:
        text: the text drawing (:func:`tree_text` of the tree as built).
        files: the files written, by kind (``txt``, ``dot`` and those of ``IMAGE_FORMATS``
            rendered).
        missing: a message when images were skipped, else ''.
    """

    text: str
    files: dict[str, Path]
    missing: str


def draw_tree(
    output_dir: Path,
    config: TreeConfig | None = None,
    name: str = "rtff_tree",
    blackboard: bool = False,
) -> TreeDrawing:
    """Write the tree of ``config`` as text, dot and (with Graphviz installed) SVG and PNG.

    Args:
        output_dir: folder for the files (created if needed).
        config: the tree's configuration, whose thresholds the drawing shows (e.g.
            ``TreeConfig(visual_servo=False)`` for w/o VS); None: the defaults.
        name: stem of the file names.
        blackboard: list in each node of the graph the blackboard keys it reads and writes.

    Returns:
        The drawing and the paths written.
    """
    output_dir.mkdir(parents=True, exist_ok=True)
    py_trees.blackboard.Blackboard.clear()
    root = create_root(config)
    text = tree_text(root)
    files = {"txt": output_dir / f"{name}.txt", "dot": output_dir / f"{name}.dot"}
    files["txt"].write_text(text + "\n", encoding="utf-8")
    graph = tree_graph(root, blackboard)
    files["dot"].write_text(graph.to_string(), encoding="utf-8")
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
