"""Episodes through the CAN bus: the whole stack against the controller emulator, in real time."""

import json

import app.run_episode
from app.assembly import assemble
from app.cli import main
from hardware.real.can.protocol import ControllerState, Mode


def run_json(tmp_path, *flags: str) -> dict:
    """``rtff run --cell can-emulated --estimator oracle`` with ``flags``; its JSON summary."""
    out = tmp_path / "run.json"
    argv = ["run", "--cell", "can-emulated", "--estimator", "oracle", "--no-record"]
    assert main([*argv, "--json", str(out), *flags]) == 0
    return json.loads(out.read_text())


def test_a_short_episode_through_the_bus_presses_and_reports_its_link(tmp_path, capsys):
    result = run_json(tmp_path, "--seed", "0", "--timeout", "6")
    link = result["cell"]["link"]
    assert result["config"]["cell"]["type"] == "can-emulated"
    assert result["max_force_n"] > 2.0  # the expert pressed through the emulator
    assert link["fault"] == "" and result["safety_fault"] == ""
    assert link["round_trips"] > 0 and link["round_trip_ms"][0] <= link["round_trip_ms"][1]
    assert 0.0 < link["bus_load"] < 1.0
    # a wall-clock run: on a machine loaded beyond its cores the receiver can miss a few frames
    # (64 once, with three test runs sharing two cores); more would be a broken link
    assert link["frames_lost"] <= 0.01 * link["frames_received"]
    assert result["timing"]["periods"] > 0
    assert result["cell"]["emulator"]["fault"] == ""
    out = capsys.readouterr().out
    assert "CAN link" in out and "round trip" in out and "500 Hz sender" in out


def test_a_controller_fault_on_the_bus_stops_the_tree_safely(tmp_path, capsys):
    fault = "cell.bus_faults=[{type: controller_fault, code: 6, start_s: 3.0}]"
    result = run_json(tmp_path, "--seed", "0", "--timeout", "8", "--set", fault)
    assert result["ended_by"] == "safety"
    assert result["safety_fault"] == "CAN: controller fault DRIVE_FAULT (6)"
    assert result["cell"]["link"]["fault_at_s"] >= 3.0
    assert result["cell"]["emulator"]["fault"] == "DRIVE_FAULT"
    assert "link fault      CAN: controller fault DRIVE_FAULT (6)" in capsys.readouterr().out


def test_ctrl_c_lifts_the_pads_says_goodbye_and_closes_the_bus(monkeypatch, capsys):
    built = []

    def assemble_and_keep(config):
        built.append(assemble(config))
        return built[-1]

    def interrupt(progress):
        if progress.point.time_s > 2.0:  # pressing by now
            raise KeyboardInterrupt

    monkeypatch.setattr(app.run_episode, "assemble", assemble_and_keep)
    monkeypatch.setattr("app.commands.run.ProgressLine.__call__", lambda self, p: interrupt(p))
    argv = ["run", "--cell", "can-emulated", "--estimator", "oracle", "--no-record"]
    assert main(argv) == 130
    assert "rtff: interrupted" in capsys.readouterr().err
    cell = built[0].cell
    received = cell.emulator.stats.commands_received()
    assert set(received["mode"][-20:]) == {Mode.LIFT}  # it lifted before it let go
    assert cell.emulator.state == ControllerState.HOLDING  # the SHUTDOWN heartbeat was heard
    assert not cell.bridge.is_connected()
