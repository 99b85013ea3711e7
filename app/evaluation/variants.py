"""Variants of the method evaluated by ``rtff evaluate``: the full method and its ablations.

A :class:`Variant` is a named :class:`~app.config.RunConfig`. Its name says what it is: the row
(``Full``, ``w/o VS``, ``Type 1: cotton_light``, ``80 % scale``) and, in parentheses, the
estimator, the coarse policy where it is not the default expert, and the keys that differ from
the defaults (:func:`describe`), e.g. ``Full (oracle estimator)`` or
``w/o VS (learned estimator, fabric denim)``. ``--suite paper`` evaluates the rows of the method's
Table I that exist here: the full method, the ablation without visual servoing, the five
generalisation fabrics and the panel at 80 % scale, each a change of one key of the base config.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from app.config import RunConfig
from hardware.sim.materials import MATERIAL_PRESETS

GENERALISATION_FABRICS = tuple(name for name in MATERIAL_PRESETS if name != "default")
DEFAULT_COARSE_POLICY = "expert"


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


def _setup(config: RunConfig) -> list[str]:
    """What a row runs with: the estimator, a coarse policy other than the expert, the panel."""
    parts = [f"{config.estimator.get_choice_name(type(config.estimator))} estimator"]
    coarse = config.coarse.get_choice_name(type(config.coarse))
    if coarse != DEFAULT_COARSE_POLICY:
        parts.append(f"{coarse} coarse policy")
    panel = config.panel
    if panel.template is not None:
        parts.append(f"template {Path(panel.template).name}")
    parts += [
        f"{key} {value}"
        for key, value in (("piece", panel.piece), ("size", panel.size))
        if value is not None
    ]
    return parts


def _label(row: str, parts: list[str]) -> str:
    return f"{row} ({', '.join(parts)})"


def describe(config: RunConfig) -> str:
    """The label of a config's row, e.g. ``Full (oracle estimator)``.

    The row is ``w/o VS`` without visual servoing, else ``Full``; the parentheses name the
    estimator, the coarse policy where it is not the expert, and the template, piece, size,
    fabric and scale where they are not the defaults, e.g.
    ``w/o VS (learned estimator, mact coarse policy, fabric denim, 80 % scale)``. ``rtff evaluate``
    names its single variant with it, and ``rtff run`` can name its run the same way.
    """
    row = "Full" if config.tree.visual_servo else "w/o VS"
    parts = _setup(config)
    fabric = getattr(config.cell, "fabric", "default")
    if fabric != "default":
        parts.append(f"fabric {fabric}")
    if config.panel.scale != 1.0:
        parts.append(f"{config.panel.scale * 100:g} % scale")
    return _label(row, parts)


def paper_suite(base: RunConfig) -> list[Variant]:
    """The rows of Table I that exist: full, w/o VS, the five fabrics, 80 % scale.

    ``base`` carries the keys shared by every row (estimator, coarse policy, template, ...), which
    every row's name states: ``Full (oracle estimator)``, ``w/o VS (oracle estimator)``,
    ``Type 1: cotton_light (oracle estimator)``, ..., ``80 % scale (oracle estimator)``.
    """
    full = replace(
        base,
        tree=replace(base.tree, visual_servo=True),
        panel=replace(base.panel, scale=1.0),
        cell=replace(base.cell, fabric="default"),
    )
    no_vs = replace(full, tree=replace(full.tree, visual_servo=False))
    setup = _setup(full)
    rows = [Variant(describe(full), full), Variant(describe(no_vs), no_vs)]
    rows += [
        Variant(
            _label(f"Type {k}: {fabric}", setup),
            replace(full, cell=replace(full.cell, fabric=fabric)),
        )
        for k, fabric in enumerate(GENERALISATION_FABRICS, start=1)
    ]
    rows.append(
        Variant(_label("80 % scale", setup), replace(full, panel=replace(full.panel, scale=0.8)))
    )
    return rows


def mact_suite(
    base: RunConfig, no_mesh: Path | None = None, segmented_depth: Path | None = None
) -> list[Variant]:
    """MACT's rows of Table I beside the expert's Full row, all with ``base``'s estimator.

    The rows: the expert's Full row, MACT's Full row (MACT ▸ handoff ▸ VS) and w/o VS row (MACT
    alone), and, where their checkpoints are given (``rtff train-mact --ablation``), ablation (ii)
    without ``V̂`` and ``E_t`` and (iii) with ``D^SEG`` instead. MACT's checkpoint is ``base``'s
    when its coarse policy is MACT, else the shipped one.
    """
    from control.policies.expert import ExpertConfig
    from control.policies.mact.coarse import MACTCoarseConfig

    coarse = base.coarse if isinstance(base.coarse, MACTCoarseConfig) else MACTCoarseConfig()
    full = replace(base, tree=replace(base.tree, visual_servo=True), coarse=coarse)
    expert = replace(full, coarse=ExpertConfig())
    no_vs = replace(full, tree=replace(full.tree, visual_servo=False))
    rows = [Variant(describe(c), c) for c in (expert, full, no_vs)]
    setup = _setup(full)
    for label, checkpoint in (
        ("(ii) w/o V̂ and E_t", no_mesh),
        ("(iii) with D^SEG", segmented_depth),
    ):
        if checkpoint is not None:
            ablation = replace(full, coarse=replace(coarse, checkpoint=Path(checkpoint)))
            rows.append(Variant(_label(label, setup), ablation))
    return rows
