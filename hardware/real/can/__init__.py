"""The dual-arm bridge over CAN.

The protocol (``rtff_cell.dbc``), the host's bridge, the controller emulator, bus fault injection
and the cells built from them (``cell.type: can`` and ``can-emulated``).
"""
