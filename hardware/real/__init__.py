"""Drivers of a real cell: the dual arm over CAN (:mod:`hardware.real.can`)."""
