import html
import re
import shutil
import subprocess

import py_trees
import pydot
import pytest

from app import view_tree
from app.cli import main
from app.config import RunConfig, TaskConfig
from app.run_episode import run_task
from behaviors.config import GuardThresholds, Hysteresis, SafetyConfig, TreeConfig
from behaviors.tree import create_root
from perception.estimator import OracleConfig

Status = py_trees.common.Status


@pytest.fixture(autouse=True)
def clean_blackboard():
    py_trees.blackboard.Blackboard.clear()
    yield
    py_trees.blackboard.Blackboard.clear()


def plain(markup: str) -> str:
    """Graphviz or SVG text without its tags and entities, non-breaking spaces as spaces."""
    return html.unescape(re.sub(r"<[^>]*>", " ", markup)).replace("\u00a0", " ")


def dot_source(config=None, blackboard=False) -> str:
    return view_tree.tree_graph(create_root(config), blackboard).to_string()


def titled(graph: pydot.Dot, title: str) -> list[pydot.Node]:
    """The nodes of the tree's subgraph whose label's title (its bold first line) is ``title``."""
    nodes = graph.get_subgraph("tree")[0].get_nodes()
    return [node for node in nodes if f"<b>{title}</b>" in (node.get("label") or "")]


def test_draws_text_and_dot_and_says_why_images_are_missing(tmp_path, monkeypatch):
    monkeypatch.setattr(view_tree.shutil, "which", lambda program: None)
    drawing = view_tree.draw_tree(tmp_path)
    assert set(drawing.files) == {"txt", "dot"}
    assert "graphviz" in drawing.missing.lower()
    dot = drawing.files["dot"].read_text()
    for name in ("Safety", "ServoPhase", "GraspForHandoff", "RunCoarsePolicy", "SendArmCommand"):
        assert name in dot and name in drawing.text
    assert drawing.files["txt"].read_text().strip() == drawing.text.strip()
    assert "IsFabricFlat (condition) — on at Φ ≥ 0.95; off below 0.93" in drawing.text
    assert "Done (sequence with memory)" in drawing.text and "Tasks (selector)" in drawing.text


def test_every_node_is_its_own_graph_node_labelled_with_its_plain_name():
    graph = view_tree.tree_graph(create_root())
    names = [node.get_name() for node in graph.get_subgraph("tree")[0].get_nodes()]
    assert len(names) == len(set(names)) == len(list(create_root().iterate())) + 1  # + condition
    assert len(titled(graph, "IsFabricFlat")) == 3
    assert "*" not in graph.to_string()  # py_trees' dot export stars repeated names


def test_the_safety_guard_is_drawn_with_its_condition_and_configured_limits():
    config = TreeConfig(safety=SafetyConfig(max_force_n=35.0, max_arm_age_s=0.3))
    graph = view_tree.tree_graph(create_root(config))
    (safety,), (condition,) = titled(graph, "Safety"), titled(graph, "IsSafetyStopRequired")
    (edge,) = graph.get_subgraph("tree")[0].get_edge(safety.get_name(), condition.get_name())
    assert edge.get("style") == "dashed" and "guard" in edge.get("label")
    label = plain(condition.get("label"))
    assert "pad force > 35 N" in label and "arm state older than 0.3 s" in label
    assert "e-stop" in label and "20 N" not in label
    assert "runs StopAndLift while IsSafetyStopRequired" in plain(safety.get("label"))
    text = view_tree.tree_text(create_root(config))
    assert "Safety (guard: IsSafetyStopRequired)" in text and "pad force > 35 N" in text


def test_the_thresholds_drawn_are_the_configured_ones():
    default = plain(dot_source())
    assert "on at Φ ≥ 0.95" in default and "off below 0.93" in default
    assert "on at ‖ē‖ ≤ 0.05 m" in default and "on at min F_z ≥ 2.5 N" in default
    text = view_tree.tree_text(create_root())
    assert "‖ē‖ ≤ 0.005 m and |θ| ≤ 0.5° for 5 fresh estimates in a row" in text
    thresholds = GuardThresholds(flatness=Hysteresis(0.97, 0.9, above=True))
    changed = plain(dot_source(TreeConfig(thresholds=thresholds)))
    assert "on at Φ ≥ 0.97" in changed and "off below 0.9 " in changed
    assert "Φ ≥ 0.95" not in changed


def test_rtff_view_tree_draws_the_resolved_config(tmp_path, capsys):
    out = tmp_path / "tree"
    flags = ["--set", "tree.thresholds.flatness.enter=0.97", "--set", "tree.safety.max_force_n=30"]
    assert main(["view-tree", "--out", str(out), *flags]) == 0
    printed = capsys.readouterr().out
    assert "on at Φ ≥ 0.97" in printed and "pad force > 30 N" in printed
    assert "Φ ≥ 0.97" in plain((out / "rtff_tree.dot").read_text())


def test_the_graph_has_a_legend_and_a_font_with_every_glyph():
    graph = view_tree.tree_graph(create_root(), blackboard=True)
    (legend,) = graph.get_subgraph("cluster_legend")
    titles = " ".join(node.get("label") or "" for node in legend.get_nodes())
    for kind in view_tree.LEGEND:
        assert f"<b>{kind.name}</b>" in titles
    dot = graph.to_string()
    assert 'fontname="DejaVu Sans"' in dot and 'face="DejaVu Sans Mono"' in dot
    if shutil.which("fc-list") is None:
        pytest.skip("fontconfig's 'fc-list' is not installed, so glyph coverage is not checked")
    glyphs = sorted({char for char in plain(dot) if ord(char) > 127} - {"\u00a0"})
    assert {"Φ", "≥", "‖", "θ", "°"} <= set(glyphs)
    charset = " ".join(f"{ord(char):x}" for char in glyphs)
    for font in (view_tree.FONT, view_tree.KEY_FONT):
        found = subprocess.run(
            ["fc-list", f"{font}:charset={charset}", "family"], capture_output=True, text=True
        ).stdout
        assert font in found, f"{font} is not installed or lacks one of {glyphs}"


def test_the_without_vs_tree_lists_blackboard_keys_only_when_asked():
    config = TreeConfig(visual_servo=False, coarse_only_duration_s=60.0)
    assert "/fabric/estimate" not in dot_source(config)
    text = view_tree.tree_text(create_root(config))
    assert "ServoPhase" not in text and "HasTimeElapsed (condition) — succeeds after 60 s" in text
    graph = view_tree.tree_graph(create_root(config), blackboard=True)
    (condition,), (elapsed,) = (
        titled(graph, "IsSafetyStopRequired"),
        titled(graph, "HasTimeElapsed"),
    )
    assert "writes /safety/fault" in plain(condition.get("label"))
    assert "/camera/frame" in plain(condition.get("label"))
    assert "reads  /time/now" in plain(elapsed.get("label"))


def test_renders_png_and_svg_with_graphviz(tmp_path):
    if shutil.which("dot") is None:
        pytest.skip("Graphviz 'dot' is not installed (apt-get install graphviz)")
    drawing = view_tree.draw_tree(tmp_path, blackboard=True)
    assert drawing.missing == ""
    assert drawing.files["png"].read_bytes()[:4] == b"\x89PNG"
    svg = drawing.files["svg"].read_text()
    text = plain(svg)
    assert svg.lstrip().startswith("<?xml") and "*" not in text
    assert "IsSafetyStopRequired" in text and "pad force > 20 N" in text
    assert "on at Φ ≥ 0.95" in text and "Legend" in text
    assert 'font-family="DejaVu Sans"' in svg


class Says(py_trees.behaviour.Behaviour):
    """A leaf that returns its statuses in turn (the last one from then on) and says which."""

    def __init__(self, name: str, *statuses: Status) -> None:
        super().__init__(name)
        self.statuses = list(statuses)

    def update(self) -> Status:
        status = self.statuses.pop(0) if len(self.statuses) > 1 else self.statuses[0]
        self.feedback_message = f"said {status.name.lower()}"
        return status


def test_the_live_snapshot_shows_this_ticks_statuses_only_with_distinct_marks():
    check = Says("Check", Status.SUCCESS, Status.FAILURE)
    guarded = py_trees.composites.Sequence(
        "Guarded", memory=False, children=[check, Says("Act", Status.RUNNING)]
    )
    root = py_trees.composites.Selector(
        "Tasks", memory=False, children=[guarded, Says("Fallback", Status.RUNNING)]
    )
    tree = py_trees.trees.BehaviourTree(root)
    live = view_tree.LiveSnapshot(tree)
    marks = [*view_tree.STATUS_MARKS.values(), view_tree.NOT_TICKED]
    assert len(set(marks)) == 4
    tree.tick()
    first = live.text().splitlines()
    assert first[0] == view_tree.STATUS_LEGEND
    assert first[1:] == [
        "▶ Tasks (selector)",
        "├── ▶ Guarded (sequence)",
        "│   ├── ✓ Check (action) — said success",
        "│   └── ▶ Act (action) — said running",
        "└── · Fallback (action)",
    ]
    tree.tick()  # Check fails: Act is not ticked, but keeps its feedback message
    assert live.text().splitlines()[1:] == [
        "▶ Tasks (selector)",
        "├── ✗ Guarded (sequence)",
        "│   ├── ✗ Check (action) — said failure",
        "│   └── · Act (action)",
        "└── ▶ Fallback (action) — said running",
    ]


def test_rtff_runs_live_tree_is_the_snapshot_of_each_tick():
    config = RunConfig(estimator=OracleConfig(), task=TaskConfig(seed=1, timeout_s=0.1))
    snapshots = []
    run_task(config, lambda p: snapshots.append(p.tree_snapshot), show_tree=True)
    first = snapshots[0].splitlines()
    assert first[0] == view_tree.STATUS_LEGEND
    lines = {line.split(" (")[0].lstrip("│├└─ "): line for line in first[1:]}
    assert lines["✗ Safety"].endswith("(guard: IsSafetyStopRequired)")
    assert lines["· StopAndLift"].endswith("(action)")
    assert lines["▶ RunCoarsePolicy"].startswith("│       └── ▶ RunCoarsePolicy (action) — ")
    assert "\x1b" not in snapshots[0] and "[o]" not in snapshots[0]
