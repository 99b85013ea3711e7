import itertools

import pytest

from hardware.real.can.bus_load import EVENT_DRIVEN, bus_budget, frame_bits, main
from hardware.real.can.protocol import STATE_PARTS, CellProtocol, shipped_protocol

SHIPPED = bus_budget()


def stuff_bits(bits):
    """Stuff bits a transmitter inserts into ``bits``: one after every 5 equal bits sent, the
    stuff bits themselves counted in the runs."""
    inserted, run, previous = 0, 0, None
    for bit in bits:
        run = run + 1 if bit == previous else 1
        previous = bit
        if run == 5:
            inserted += 1
            run, previous = 1, 1 - bit
    return inserted


@pytest.mark.parametrize("length", range(1, 15))
def test_the_most_stuff_bits_of_n_bits_is_n_minus_1_over_4(length):
    most = max(stuff_bits(bits) for bits in itertools.product((0, 1), repeat=length))
    assert most == (length - 1) // 4


def test_frame_bits_of_an_8_and_a_0_byte_frame():
    # Nominal: SOF 1 + ID 11 + RTR 1 + IDE 1 + r0 1 + DLC 4 + data 8n + CRC 15 + CRC delimiter 1
    # + ACK 2 + EOF 7 + interframe space 3 = 47 + 8n: 111 for 8 bytes, 47 for none.
    # Stuffing covers SOF to the end of the CRC sequence, 34 + 8n bits, so at most
    # (34 + 8n - 1) // 4 stuff bits (see the test above): 97 // 4 = 24 and 33 // 4 = 8.
    assert frame_bits(8, worst_case=False) == 111
    assert frame_bits(8, worst_case=True) == 111 + 24
    assert frame_bits(0, worst_case=False) == 47
    assert frame_bits(0, worst_case=True) == 47 + 8


@pytest.mark.parametrize("data_bytes", range(9))
def test_frame_bits_grow_by_a_byte_and_its_stuff_bits(data_bytes):
    assert frame_bits(data_bytes, worst_case=False) == 47 + 8 * data_bytes
    stuffed = frame_bits(data_bytes, worst_case=True) - frame_bits(data_bytes, worst_case=False)
    assert stuffed == (34 + 8 * data_bytes - 1) // 4


@pytest.mark.parametrize("data_bytes", [-1, 9, 64])
def test_frame_bits_refuse_a_length_classic_can_cannot_carry(data_bytes):
    with pytest.raises(ValueError, match="data_bytes must be 0 to 8"):
        frame_bits(data_bytes, worst_case=False)


def test_the_rows_follow_the_dbc_cycle_times():
    rows = {row.name: row for row in SHIPPED.rows}
    assert list(rows) == [message.name for message in shipped_protocol().database.messages]
    for side in ("LEFT", "RIGHT"):
        assert rows[f"CMD_{side}"].rate_hz == 500.0
        assert rows[f"CMD_{side}"].sender == "HOST"
        for part in STATE_PARTS:
            assert rows[f"{part}_{side}"].rate_hz == 250.0
            assert rows[f"{part}_{side}"].sender == "CONTROLLER"
    assert rows["HOST_HEARTBEAT"].rate_hz == rows["CTRL_STATUS"].rate_hz == 50.0
    assert rows["CMD_RIGHT"].frame_id == 0x101
    for name in EVENT_DRIVEN:
        assert rows[name].rate_hz == 0.0
        assert rows[name].cycle_time_ms == 20
        assert rows[name].load_worst == 0.0
    for row in rows.values():
        assert (row.bits_nominal, row.bits_worst) == (111, 135)
        assert row.load_nominal == pytest.approx(row.rate_hz * 111 / 1e6)
        assert row.load_worst == pytest.approx(row.rate_hz * 135 / 1e6)


def test_totals_are_the_sums_of_the_rows():
    assert SHIPPED.frames_per_second == sum(row.rate_hz for row in SHIPPED.rows) == 3100.0
    assert SHIPPED.load_nominal == pytest.approx(sum(row.load_nominal for row in SHIPPED.rows))
    assert SHIPPED.load_worst == pytest.approx(sum(row.load_worst for row in SHIPPED.rows))
    assert SHIPPED.load_nominal == pytest.approx(3100 * 111 / 1e6)
    assert SHIPPED.load_worst == pytest.approx(3100 * 135 / 1e6)


def test_doubling_the_bitrate_halves_the_load():
    doubled = bus_budget(bitrate=2_000_000)
    assert doubled.load_nominal == pytest.approx(SHIPPED.load_nominal / 2)
    assert doubled.load_worst == pytest.approx(SHIPPED.load_worst / 2)
    for row, fast in zip(SHIPPED.rows, doubled.rows, strict=True):
        assert fast.load_worst == pytest.approx(row.load_worst / 2)
        assert fast.rate_hz == row.rate_hz


def test_the_shipped_protocol_fits_in_half_the_bus_even_with_both_estops_active():
    assert SHIPPED.bitrate == 1_000_000
    assert SHIPPED.load_worst < 0.5
    estops = sum(
        row.bits_worst * 1000 / row.cycle_time_ms for row in SHIPPED.rows if not row.rate_hz
    )
    assert SHIPPED.load_worst + estops / SHIPPED.bitrate < 0.5


@pytest.mark.parametrize("bitrate", [0, -500_000])
def test_an_invalid_bitrate_is_refused(bitrate, capsys):
    with pytest.raises(ValueError, match=f"bitrate must be positive, got {bitrate}"):
        bus_budget(bitrate=bitrate)
    with pytest.raises(SystemExit) as exit_info:
        main(["--bitrate", str(bitrate)])
    assert exit_info.value.code == 2
    assert "bitrate must be positive" in capsys.readouterr().err


def test_the_markdown_has_a_row_per_periodic_message_and_a_total(capsys):
    main([])
    text = capsys.readouterr().out
    assert text.strip() == SHIPPED.markdown()
    table = [line for line in text.splitlines() if line.startswith("|")]
    header, rule, *rows, total = table
    assert header.split("|")[1:3] == [" Message ", " ID "]
    assert set(rule) <= set("|-:")
    periodic = [row for row in SHIPPED.rows if row.rate_hz]
    assert len(rows) == len(periodic) == 12
    for line, row in zip(rows, periodic, strict=True):
        assert line.startswith(f"| {row.name} | 0x{row.frame_id:03X} | {row.sender} |")
    assert "| CMD_LEFT | 0x100 | HOST | 500 | 111 | 135 | 5.55 | 6.75 |" in rows
    assert total == "| **Total** | | | 3100 | | | **34.41** | **41.85** |"
    for name in EVENT_DRIVEN:
        assert name not in "\n".join(table)
        assert f"Event-driven, not in the total: {name}" in text


def test_a_protocol_of_shorter_frames_and_no_cycle_time(tmp_path):
    dbc = tmp_path / "small.dbc"
    dbc.write_text(
        'VERSION ""\n\nNS_ :\n\tBA_DEF_\n\tBA_\n\tBA_DEF_DEF_\n\nBS_:\n\nBU_: A B\n\n'
        'BO_ 16 SHORT: 4 A\n SG_ Value : 0|8@1+ (1,0) [0|255] "" B\n\n'
        'BO_ 17 SILENT: 8 B\n SG_ Value : 0|8@1+ (1,0) [0|255] "" A\n\n'
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;\nBA_DEF_DEF_ "GenMsgCycleTime" 0;\n'
        'BA_ "GenMsgCycleTime" BO_ 16 10;\n'
    )
    budget = bus_budget(CellProtocol(dbc), bitrate=500_000)
    short, silent = budget.rows
    assert (short.name, short.rate_hz) == ("SHORT", 100.0)
    assert (short.bits_nominal, short.bits_worst) == (47 + 32, 47 + 32 + 65 // 4)
    assert short.load_worst == pytest.approx(100 * 95 / 500_000)
    assert (silent.rate_hz, silent.cycle_time_ms, silent.load_nominal) == (0.0, 0, 0.0)
    assert budget.load_worst == short.load_worst
    assert "Event-driven, not in the total: SILENT (0x011, B)." in budget.markdown()
