"""rtff's MACT as a LeRobot policy plug-in: importing this registers ``mact`` and ``mact_paper``.

LeRobot's scripts call ``register_third_party_plugins()``, which imports every installed
distribution named ``lerobot_policy_*``; the factory then finds ``MACTPolicy`` and
``make_mact_pre_post_processors`` beside ``control.policies.mact.configuration_mact``.
"""

from control.policies.mact.configuration_mact import MACTConfig, MACTPaperConfig
from control.policies.mact.modeling_mact import MACTPaperPolicy, MACTPolicy
from control.policies.mact.processor_mact import make_mact_pre_post_processors

__all__ = [
    "MACTConfig",
    "MACTPaperConfig",
    "MACTPaperPolicy",
    "MACTPolicy",
    "make_mact_pre_post_processors",
]
