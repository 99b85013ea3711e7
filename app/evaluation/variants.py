"""Variants of the method evaluated by ``rtff evaluate``: the full method and its ablations.

A :class:`Variant` is a named :class:`~app.config.RunConfig`. ``--suite paper`` evaluates the rows
of the method's Table I that exist here: the full method, the ablation without visual servoing,
the five generalisation fabrics and the panel at 80 % scale, each a change of one key of the base
config.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

from app.config import RunConfig
from hardware.sim.materials import MATERIAL_PRESETS

GENERALISATION_FABRICS = tuple(name for name in MATERIAL_PRESETS if name != "default")


@dataclass(frozen=True)
class Variant:
    """One row of the report.

    Attributes:
        name: the row's label.
        config: the run config of its trials (each trial sets the task's seed, target and start).
    """

    name: str
    config: RunConfig

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("a variant needs a non-empty name")


def describe(config: RunConfig) -> str:
    """A label built from the keys that differ from the full method with the oracle."""
    parts = []
    if not config.tree.visual_servo:
        parts.append("w/o VS")
    estimator = config.estimator.get_choice_name(type(config.estimator))
    if estimator != "oracle":
        parts.append(f"{estimator} estimator")
    coarse = config.coarse.get_choice_name(type(config.coarse))
    if coarse != "expert":
        parts.append(coarse)
    fabric = getattr(config.cell, "fabric", "default")
    if fabric != "default":
        parts.append(f"fabric {fabric}")
    if config.panel.scale != 1.0:
        parts.append(f"{config.panel.scale:.0%} scale")
    if config.panel.template is not None:
        parts.append(f"template {config.panel.template}")
    return "Full" if not parts else ", ".join(parts)


def paper_suite(base: RunConfig) -> list[Variant]:
    """The rows of Table I that exist: full, w/o VS, the five fabrics, 80 % scale.

    ``base`` carries the keys shared by every row (estimator, coarse policy, template, ...).
    """
    full = replace(
        base,
        tree=replace(base.tree, visual_servo=True),
        panel=replace(base.panel, scale=1.0),
        cell=replace(base.cell, fabric="default"),
    )
    rows = [
        Variant("Full", full),
        Variant("w/o VS", replace(full, tree=replace(full.tree, visual_servo=False))),
    ]
    rows += [
        Variant(f"Type {k} ({fabric})", replace(full, cell=replace(full.cell, fabric=fabric)))
        for k, fabric in enumerate(GENERALISATION_FABRICS, start=1)
    ]
    rows.append(Variant("80 % scale", replace(full, panel=replace(full.panel, scale=0.8))))
    return rows
