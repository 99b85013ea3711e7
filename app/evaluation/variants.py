"""Variants of the method evaluated by ``rtff evaluate``: the full method and its ablations.

A :class:`Variant` is a combination of the evaluation flags (``--no-vs``, ``--estimator``,
``--coarse``, ``--fabric``, ``--scale``, ``--template``). ``--suite paper`` evaluates the rows of
the method's Table I that exist here: the full method, the ablation without visual servoing, the
five generalisation fabrics and the panel at 80 % scale.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from hardware.sim.materials import MATERIAL_PRESETS, load_material

ESTIMATORS = ("oracle", "learned")
COARSE_POLICIES = ("expert", "mact")
GENERALISATION_FABRICS = tuple(name for name in MATERIAL_PRESETS if name != "default")


@dataclass(frozen=True)
class Variant:
    """One row of the report.

    Attributes:
        name: the row's label.
        visual_servo: False for the ablation "w/o VS" (coarse policy only, up to 90 s).
        estimator: ``"oracle"`` or ``"learned"``.
        coarse: ``"expert"`` or ``"mact"``.
        fabric: a material preset name or a YAML file path.
        scale: the panel's scale factor.
        template: a panel outline file (DXF/JSON), or None for the default panel.
        checkpoint: the MeshGAT checkpoint of the learned estimator, or None.
    """

    name: str = "Full"
    visual_servo: bool = True
    estimator: str = "oracle"
    coarse: str = "expert"
    fabric: str = "default"
    scale: float = 1.0
    template: str | None = None
    checkpoint: str | None = None

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a variant needs a non-empty name")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"estimator must be one of {ESTIMATORS}, got {self.estimator!r}")
        if self.coarse not in COARSE_POLICIES:
            raise ValueError(f"coarse must be one of {COARSE_POLICIES}, got {self.coarse!r}")
        if self.estimator == "learned" and self.checkpoint is None:
            raise ValueError("--estimator learned needs --checkpoint (a MeshGAT .safetensors)")
        if not 0.3 <= self.scale <= 1.5:
            raise ValueError(f"scale must lie in [0.3, 1.5], got {self.scale}")
        load_material(self.fabric)  # a bad preset name or file fails here, naming it


def describe(variant: Variant) -> str:
    """A label built from the flags that differ from the full method."""
    parts = []
    if not variant.visual_servo:
        parts.append("w/o VS")
    if variant.estimator != "oracle":
        parts.append(f"{variant.estimator} estimator")
    if variant.coarse != "expert":
        parts.append(variant.coarse)
    if variant.fabric != "default":
        parts.append(f"fabric {variant.fabric}")
    if variant.scale != 1.0:
        parts.append(f"{variant.scale:.0%} scale")
    if variant.template is not None:
        parts.append(f"template {variant.template}")
    return "Full" if not parts else ", ".join(parts)


def paper_suite(base: Variant) -> list[Variant]:
    """The rows of Table I that exist: full, w/o VS, the five fabrics, 80 % scale.

    ``base`` carries the flags shared by every row (estimator, coarse policy, template).
    """
    full = replace(base, name="Full", visual_servo=True, fabric="default", scale=1.0)
    rows = [full, replace(full, name="w/o VS", visual_servo=False)]
    rows += [
        replace(full, name=f"Type {k} ({fabric})", fabric=fabric)
        for k, fabric in enumerate(GENERALISATION_FABRICS, start=1)
    ]
    rows.append(replace(full, name="80 % scale", scale=0.8))
    return rows
