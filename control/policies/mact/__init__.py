"""MACT, the Mesh Action Chunking Transformer, as a LeRobot policy (``--policy.type=mact``).

``features`` names what a demonstration frame holds and how depth is stored; the LeRobot
policy type is ``configuration_mact`` / ``modeling_mact`` / ``processor_mact``.
"""
