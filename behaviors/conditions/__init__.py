"""Guards of the RTFF tree, one per module."""
