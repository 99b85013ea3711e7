from tree_harness import COARSE, HANDOFF, TreeHarness, drive_to

from app.view_tree import LiveSnapshot


def line_of(snapshot: str, name: str) -> str:
    return next(line for line in snapshot.splitlines() if f" {name} (" in line)


def test_the_live_snapshot_of_the_tree_shows_this_ticks_nodes_only(template):
    h = TreeHarness(template)
    live = LiveSnapshot(h.tree)
    drive_to(h, HANDOFF)
    assert "▶ GraspForHandoff (action) — attempt 1" in line_of(live.text(), "GraspForHandoff")
    h.fabric(0.5, 0.2)  # wrinkled again: the coarse phase takes over
    assert h.tick() == COARSE
    snapshot = live.text()
    assert line_of(snapshot, "GraspForHandoff").endswith("· GraspForHandoff (action)")
    assert "▶ RunCoarsePolicy (action) — coarse: ‖ē‖=0.200 m" in snapshot
    assert "✗ IsFabricFlat (condition) — Φ=0.5 >= 0.93: fails" in snapshot
    assert line_of(snapshot, "Safety").endswith("✗ Safety (guard: IsSafetyStopRequired)")
    assert line_of(snapshot, "StopAndLift").endswith("· StopAndLift (action)")
    assert line_of(snapshot, "Done").endswith("✗ Done (sequence with memory)")
