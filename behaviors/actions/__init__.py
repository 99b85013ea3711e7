"""Leaves of the RTFF tree that sense or act, one per module."""
