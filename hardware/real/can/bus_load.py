"""The bus budget of the cell's protocol: how much of the CAN bus its periodic messages occupy.

Each message's rate comes from the DBC's ``GenMsgCycleTime``; its frame length is that of a
classic CAN frame with an 11-bit identifier, nominal (no stuff bits) and in the worst case of bit
stuffing. The e-stop messages carry a cycle time too, but they are sent only while an e-stop is
active (:data:`EVENT_DRIVEN`): the normal budget counts them at 0 Hz and lists them apart.

Run ``python -m hardware.real.can.bus_load [--bitrate N]`` for the budget as a Markdown table.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from hardware.real.can.protocol import CellProtocol, shipped_protocol

DEFAULT_BITRATE = 1_000_000
"""The cell's bitrate, bit/s."""

EVENT_DRIVEN = frozenset({"HOST_ESTOP", "CTRL_ESTOP"})
"""Messages whose DBC cycle time is their repeat period while active, not a steady rate."""

_FRAME_OVERHEAD_BITS = 47
"""SOF 1, ID 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15, CRC delimiter 1, ACK 2, EOF 7, IFS 3."""
_STUFFED_OVERHEAD_BITS = 34
"""The overhead bits subject to stuffing: SOF to the end of the CRC sequence."""
_MAX_DATA_BYTES = 8


def frame_bits(data_bytes: int, worst_case: bool) -> int:
    """Length in bits of a classic CAN frame (11-bit identifier), interframe space included.

    Args:
        data_bytes: its data length, 0 to 8.
        worst_case: add the most stuff bits the frame can need; otherwise none.

    Raises:
        ValueError: a data length outside 0 to 8.
    """
    if not 0 <= data_bytes <= _MAX_DATA_BYTES:
        raise ValueError(f"data_bytes must be 0 to {_MAX_DATA_BYTES}, got {data_bytes}")
    bits = _FRAME_OVERHEAD_BITS + 8 * data_bytes
    if worst_case:
        # A stuff bit follows the first 5 equal bits, then every 4 more (it starts the next run).
        bits += (_STUFFED_OVERHEAD_BITS + 8 * data_bytes - 1) // 4
    return bits


@dataclass(frozen=True)
class MessageLoad:
    """One message's share of the bus.

    Attributes:
        name: the message's name in the DBC.
        frame_id: its identifier.
        sender: the node that sends it.
        cycle_time_ms: the DBC's cycle time (0: none given).
        rate_hz: frames per second in the budget (0 for an event-driven message).
        bits_nominal: bits per frame without stuff bits.
        bits_worst: bits per frame with the most stuff bits.
        load_nominal: the fraction of the bus its frames take without stuff bits.
        load_worst: the fraction of the bus its frames take with the most stuff bits.
    """

    name: str
    frame_id: int
    sender: str
    cycle_time_ms: int
    rate_hz: float
    bits_nominal: int
    bits_worst: int
    load_nominal: float
    load_worst: float


@dataclass(frozen=True)
class BusBudget:
    """The bus load of every message of a protocol at one bitrate.

    Attributes:
        bitrate: bit/s.
        rows: one per message, in the DBC's order.
    """

    bitrate: int
    rows: tuple[MessageLoad, ...]

    @property
    def frames_per_second(self) -> float:
        """Frames per second of all messages together."""
        return sum(row.rate_hz for row in self.rows)

    @property
    def load_nominal(self) -> float:
        """The fraction of the bus all messages take without stuff bits."""
        return sum(row.load_nominal for row in self.rows)

    @property
    def load_worst(self) -> float:
        """The fraction of the bus all messages take with the most stuff bits."""
        return sum(row.load_worst for row in self.rows)

    def markdown(self) -> str:
        """The budget as a Markdown table: a row per periodic message and a total.

        Each event-driven message follows on a line of its own, with its load while active.
        """
        lines = [
            f"Bus load at {self.bitrate / 1e6:g} Mbit/s (classic CAN, 11-bit identifiers; "
            "worst case: the most stuff bits).",
            "",
            "| Message | ID | Sender | Rate (Hz) | Bits nominal | Bits worst "
            "| Load nominal (%) | Load worst (%) |",
            "|---|---|---|---:|---:|---:|---:|---:|",
        ]
        for row in self.rows:
            if row.rate_hz:
                lines.append(
                    f"| {row.name} | 0x{row.frame_id:03X} | {row.sender} | {row.rate_hz:g} "
                    f"| {row.bits_nominal} | {row.bits_worst} | {100 * row.load_nominal:.2f} "
                    f"| {100 * row.load_worst:.2f} |"
                )
        lines.append(
            f"| **Total** | | | {self.frames_per_second:g} | | "
            f"| **{100 * self.load_nominal:.2f}** | **{100 * self.load_worst:.2f}** |"
        )
        events = [row for row in self.rows if not row.rate_hz]
        if events:
            lines.append("")
        for row in events:
            line = (
                f"Event-driven, not in the total: {row.name} (0x{row.frame_id:03X}, {row.sender})"
            )
            if row.cycle_time_ms:
                active_load = row.bits_worst * 1000 / row.cycle_time_ms / self.bitrate
                line += (
                    f", every {row.cycle_time_ms} ms while active: {100 * active_load:.2f} % worst"
                )
            lines.append(line + ".")
        return "\n".join(lines)


def bus_budget(protocol: CellProtocol | None = None, bitrate: int = DEFAULT_BITRATE) -> BusBudget:
    """The bus budget of ``protocol``'s messages.

    Args:
        protocol: the protocol (default: the shipped one).
        bitrate: the bus's bitrate, bit/s.

    Raises:
        ValueError: a bitrate that is not positive.
    """
    if bitrate <= 0:
        raise ValueError(f"bitrate must be positive, got {bitrate}")
    protocol = shipped_protocol() if protocol is None else protocol
    rows = []
    for message in protocol.database.messages:
        cycle_time_ms = message.cycle_time or 0
        periodic = cycle_time_ms > 0 and message.name not in EVENT_DRIVEN
        rate_hz = 1000.0 / cycle_time_ms if periodic else 0.0
        bits_nominal = frame_bits(message.length, worst_case=False)
        bits_worst = frame_bits(message.length, worst_case=True)
        rows.append(
            MessageLoad(
                name=message.name,
                frame_id=message.frame_id,
                sender=", ".join(message.senders),
                cycle_time_ms=cycle_time_ms,
                rate_hz=rate_hz,
                bits_nominal=bits_nominal,
                bits_worst=bits_worst,
                load_nominal=rate_hz * bits_nominal / bitrate,
                load_worst=rate_hz * bits_worst / bitrate,
            )
        )
    return BusBudget(bitrate, tuple(rows))


def main(argv: list[str] | None = None) -> None:
    """Print the shipped protocol's bus budget as a Markdown table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bitrate", type=int, default=DEFAULT_BITRATE, help="bit/s")
    args = parser.parse_args(argv)
    try:
        budget = bus_budget(bitrate=args.bitrate)
    except ValueError as error:
        parser.error(str(error))
    print(budget.markdown())


if __name__ == "__main__":
    main()
