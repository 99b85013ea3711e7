"""Fidelity scenarios of a simulated fabric table: scripted pad motions and what they measure.

Each scenario is a list of :class:`Phase` (the commands both pads hold and for how long) run on
any :class:`FabricTable`: rtff's :class:`~hardware.sim.physics.FabricTablePhysics`, or another
simulator wrapped in the same few methods (the MuJoCo cross-check of the fidelity benchmark).
While a scenario runs, the panel is sampled every ``sample_s`` and each sample's per-edge strain
``ε = L / L_0 - 1`` is taken against the template's rest lengths, so the same numbers come out
of every backend on the same mesh.

The scenarios (all on the panel lying flat where the template puts it, pads starting just above
the fabric so they land at once):

* :func:`rest`: nothing touches the panel; it must stay where it is;
* :func:`drag`: one pad presses ``F_z`` at the panel's centre and drags it along +x (speed ramped
  up over 0.5 s, as the smoothed profiles do); with a few newtons the panel follows, near the
  slip threshold the pad stick-slips, below it the pad slides over the fabric;
* :func:`compression`: two pads press 4 N at x = ±0.12 m, slide towards each other and lift,
  leaving a ridge that real fabric keeps (its bending is soft and the table holds its feet);
* :func:`pull_apart`: two pads press either side of such a ridge and pull apart, which
  flattens the strip between them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hardware.interfaces import ArmCommand, ArmState, PanelGeometry

HOVER = ArmCommand()
LANDING_Z_M = 0.003
"""Height of a pressing pad's bottom face at the start of a scenario: it lands within a tick."""
PARKED = (0.3, 0.3, 0.05)
"""Where a pad that takes no part waits: hovering off the panel."""
DRAG_SPEED_M_S = 0.05
PAD_SPACING_M = 0.12
"""Distance of each of the compression's pads from the panel's centre."""


class FabricTable(Protocol):
    """What a scenario needs of a simulated fabric table (see :mod:`hardware.sim.physics`)."""

    def reset(self, vertices: np.ndarray, pad_positions: np.ndarray | None = None) -> None:
        """Place the panel at rest at ``vertices`` and the pads at (2, 3) ``pad_positions``."""

    def apply(self, left: ArmCommand, right: ArmCommand) -> None:
        """Command both pads until the next call."""

    def step(self, duration_s: float) -> None:
        """Advance the simulation by ``duration_s``."""

    @property
    def vertices(self) -> np.ndarray:
        """(N, 3) positions of the panel's vertices in the template's order, m."""

    def pad_poses(self) -> np.ndarray:
        """(2, 4) rows ``(x, y, z, yaw)`` of the pads (z: bottom face)."""

    def pad_states(self) -> tuple[ArmState, ArmState]:
        """Pose and sensed wrench of the left and right pad."""


@dataclass(frozen=True)
class Phase:
    """Commands both pads hold for a while.

    Attributes:
        left: the left pad's command.
        right: the right pad's command.
        duration_s: how long, s.
        label: name of the phase; phases whose label starts with ``"drag"`` are the ones whose
            pad reaction is averaged into :attr:`Trace.drag_force_n`.
    """

    left: ArmCommand
    right: ArmCommand
    duration_s: float
    label: str = ""


@dataclass(frozen=True)
class StrainStats:
    """Edge strains over a run, worst instant first.

    Attributes:
        p99: largest (over samples) 99th percentile (over edges) of the stretch ``max(ε, 0)``.
        max: largest stretch of any edge at any sample.
        max_compression: largest shortening ``max(-ε, 0)`` of any edge at any sample.
    """

    p99: float
    max: float
    max_compression: float


@dataclass
class Trace:
    """What a scenario recorded.

    Attributes:
        start: (N, 3) vertices after the first phase (the pads have landed).
        end: (N, 3) vertices at the end.
        strain: strains over every sample.
        pad_start: (2, 3) pad positions after the first phase.
        pad_end: (2, 3) pad positions at the end.
        drag_force_n: mean planar force on the left pad during the drag phases, N.
        snapshots: vertices at the end of each phase, by label.
        pad_snapshots: (2, 3) pad positions at the end of each phase, by label.
    """

    start: np.ndarray
    end: np.ndarray
    strain: StrainStats
    pad_start: np.ndarray
    pad_end: np.ndarray
    drag_force_n: float = 0.0
    snapshots: dict[str, np.ndarray] = field(default_factory=dict)
    pad_snapshots: dict[str, np.ndarray] = field(default_factory=dict)


def edge_strains(vertices: np.ndarray, template: PanelGeometry) -> np.ndarray:
    """Per-edge strain ``ε = L / L_0 - 1`` of ``vertices`` against the flat template."""
    edges = np.asarray(template.edges)
    rest = np.linalg.norm(template.vertices[edges[:, 1]] - template.vertices[edges[:, 0]], axis=1)
    lengths = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
    return lengths / rest - 1.0


def run(
    table: FabricTable,
    template: PanelGeometry,
    pad_positions: np.ndarray,
    phases: Sequence[Phase],
    sample_s: float = 0.01,
    initial: np.ndarray | None = None,
) -> Trace:
    """Run ``phases`` from the flat template (or ``initial``) with the pads at ``pad_positions``.

    Args:
        table: the simulation.
        template: the panel's template mesh (its rest lengths are the strain's reference).
        pad_positions: (2, 3) starting pad positions, m.
        phases: what the pads do; the first one lands the pads (its samples count, but
            :attr:`Trace.start` is taken after it).
        sample_s: sampling period of the strain, s.
        initial: (N, 3) vertices to start from; ``None`` starts from the flat template.

    Returns:
        The recorded :class:`Trace`.
    """
    if not phases:
        raise ValueError("a scenario needs at least one phase")
    first = template.vertices if initial is None else np.asarray(initial, dtype=float)
    table.reset(first, pad_positions=np.asarray(pad_positions, dtype=float))
    p99, stretch, shortening = 0.0, 0.0, 0.0
    drag_forces: list[float] = []
    snapshots: dict[str, np.ndarray] = {}
    pad_snapshots: dict[str, np.ndarray] = {}
    start = pad_start = None
    for index, phase in enumerate(phases):
        table.apply(phase.left, phase.right)
        samples = max(1, round(phase.duration_s / sample_s))
        for _ in range(samples):
            table.step(phase.duration_s / samples)
            strain = edge_strains(table.vertices, template)
            p99 = max(p99, float(np.percentile(np.maximum(strain, 0.0), 99)))
            stretch = max(stretch, float(strain.max()))
            shortening = max(shortening, float(-strain.min()))
            if phase.label.startswith("drag"):
                drag_forces.append(float(np.linalg.norm(table.pad_states()[0].force[:2])))
        if phase.label:
            snapshots[phase.label] = table.vertices
            pad_snapshots[phase.label] = table.pad_poses()[:, :3]
        if index == 0:
            start, pad_start = table.vertices, table.pad_poses()[:, :3]
    return Trace(
        start=start,
        end=table.vertices,
        strain=StrainStats(p99, max(stretch, 0.0), max(shortening, 0.0)),
        pad_start=pad_start,
        pad_end=table.pad_poses()[:, :3],
        drag_force_n=float(np.mean(drag_forces)) if drag_forces else 0.0,
        snapshots=snapshots,
        pad_snapshots=pad_snapshots,
    )


@dataclass(frozen=True)
class RestResult:
    """A flat panel left alone.

    Attributes:
        drift_m: largest distance any vertex moved after the panel settled, m.
        strain: edge strains.
    """

    drift_m: float
    strain: StrainStats


def rest(table: FabricTable, template: PanelGeometry, duration_s: float = 2.0) -> RestResult:
    """Leave the flat panel alone for ``duration_s`` with both pads parked off it.

    The drift is measured from the panel 0.1 s after the reset, once it rests on the table (a
    simulator may lift the template's vertices onto a rough table, as rtff's does).
    """
    pads = np.array([PARKED, (-PARKED[0], PARKED[1], PARKED[2])])
    phases = [Phase(HOVER, HOVER, 0.1, "settle"), Phase(HOVER, HOVER, duration_s, "rest")]
    trace = run(table, template, pads, phases)
    drift = float(np.linalg.norm(trace.end - trace.start, axis=1).max())
    return RestResult(drift, trace.strain)


@dataclass(frozen=True)
class DragResult:
    """One pad pressing and dragging the panel.

    Attributes:
        fz_n: pressing force, N.
        pad_travel_m: how far the pad moved while dragging, m.
        follow_ratio: mean travel of the vertices that started under the pad over the pad's.
        panel_ratio: travel of the panel's centroid over the pad's.
        drag_force_n: mean planar force on the pad while dragging (table friction), N.
        strain: edge strains.
    """

    fz_n: float
    pad_travel_m: float
    follow_ratio: float
    panel_ratio: float
    drag_force_n: float
    strain: StrainStats


def drag(
    table: FabricTable, template: PanelGeometry, fz_n: float, duration_s: float = 1.0
) -> DragResult:
    """Press one pad with ``fz_n`` at the panel's centre and drag it along +x.

    The pad lands and settles for 0.5 s, its speed ramps up to :data:`DRAG_SPEED_M_S` over 0.5 s,
    it drags for ``duration_s`` and stops for 0.2 s, still pressing.
    """
    centre = template.vertices[:, :2].mean(axis=0)
    pads = np.array([(centre[0], centre[1], LANDING_Z_M), PARKED])
    press = ArmCommand(fz=fz_n)
    phases = [Phase(press, HOVER, 0.5, "press")]
    phases += [
        Phase(ArmCommand(vx=DRAG_SPEED_M_S * k / 10, fz=fz_n), HOVER, 0.05, "ramp")
        for k in range(1, 11)
    ]
    phases += [
        Phase(ArmCommand(vx=DRAG_SPEED_M_S, fz=fz_n), HOVER, duration_s, "drag"),
        Phase(press, HOVER, 0.2, "stop"),
    ]
    trace = run(table, template, pads, phases)
    under = np.linalg.norm(trace.start[:, :2] - trace.pad_start[0, :2], axis=1) <= 0.01
    if not under.any():
        raise RuntimeError("no vertex lies within 10 mm of the pad's centre")
    travel = float(np.linalg.norm(trace.pad_end[0, :2] - trace.pad_start[0, :2]))
    moved = float(np.mean(trace.end[under, 0] - trace.start[under, 0]))
    centroid = float(trace.end[:, 0].mean() - trace.start[:, 0].mean())
    return DragResult(
        fz_n=fz_n,
        pad_travel_m=travel,
        follow_ratio=moved / travel,
        panel_ratio=centroid / travel,
        drag_force_n=trace.drag_force_n,
        strain=trace.strain,
    )


@dataclass(frozen=True)
class CompressionResult:
    """Two pads pushing the panel into a ridge, then lifting.

    Attributes:
        ridge_height_m: highest vertex while both pads still press at the end of the slide, m.
        lifted_height_m: highest vertex 2 s after the pads lifted, m.
        pads_closed_m: distance between the pads at the end of the slide, m.
        lowest_z_m: lowest vertex height seen at the end of each phase, m.
        lifted: (N, 3) the panel 2 s after the lift.
        lifted_pads: (2, 3) where the pads were then.
        strain: edge strains.
    """

    ridge_height_m: float
    lifted_height_m: float
    pads_closed_m: float
    lowest_z_m: float
    lifted: np.ndarray
    lifted_pads: np.ndarray
    strain: StrainStats

    @property
    def survival(self) -> float:
        """Lifted over pressed ridge height: how much of the ridge stood after the lift."""
        return self.lifted_height_m / self.ridge_height_m if self.ridge_height_m > 0 else 0.0


def compression(
    table: FabricTable, template: PanelGeometry, fz_n: float = 4.0, closing_m: float = 0.12
) -> CompressionResult:
    """Two pads press at x = ∓:data:`PAD_SPACING_M`, close by ``closing_m`` and lift for 2 s."""
    centre = template.vertices[:, :2].mean(axis=0)
    pads = np.array(
        [
            (centre[0] - PAD_SPACING_M, centre[1], LANDING_Z_M),
            (centre[0] + PAD_SPACING_M, centre[1], LANDING_Z_M),
        ]
    )
    press = ArmCommand(fz=fz_n)
    speed = DRAG_SPEED_M_S
    phases = [
        Phase(press, press, 0.3, "press"),
        Phase(
            ArmCommand(vx=speed, fz=fz_n),
            ArmCommand(vx=-speed, fz=fz_n),
            0.5 * closing_m / speed,
            "slide",
        ),
        Phase(press, press, 0.2, "pressed"),
        Phase(HOVER, HOVER, 2.0, "lifted"),
    ]
    trace = run(table, template, pads, phases)
    pressed = trace.snapshots["pressed"]
    return CompressionResult(
        ridge_height_m=float(pressed[:, 2].max()),
        lifted_height_m=float(trace.end[:, 2].max()),
        pads_closed_m=float(np.linalg.norm(np.diff(trace.pad_snapshots["pressed"][:, :2], axis=0))),
        lowest_z_m=float(min(s[:, 2].min() for s in trace.snapshots.values())),
        lifted=trace.end,
        lifted_pads=trace.pad_end,
        strain=trace.strain,
    )


@dataclass(frozen=True)
class PullApartResult:
    """Two pads pressing either side of a ridge and pulling apart.

    Attributes:
        band_before_m: highest vertex of the strip between the pads (within 50 mm of their
            line) before, m.
        band_after_m: the same 0.5 s after the pads lifted, m.
        end: (N, 3) the panel then.
        strain: edge strains.
    """

    band_before_m: float
    band_after_m: float
    end: np.ndarray
    strain: StrainStats


def band_height(vertices: np.ndarray, pads_xy: np.ndarray, half_width_m: float = 0.05) -> float:
    """Highest vertex between two pads, within ``half_width_m`` of the line through them, m."""
    left, right = sorted(pads_xy[:, :2].tolist())
    axis = np.subtract(right, left)
    length = float(np.linalg.norm(axis))
    offset = vertices[:, :2] - left
    along = offset @ axis / length
    across = np.abs(axis[0] * offset[:, 1] - axis[1] * offset[:, 0]) / length
    band = (along > 0.0) & (along < length) & (across < half_width_m)
    return float(vertices[band, 2].max()) if band.any() else 0.0


def pull_apart(
    table: FabricTable,
    template: PanelGeometry,
    start: np.ndarray,
    pads_xy: np.ndarray,
    fz_n: float = 4.0,
    duration_s: float = 1.1,
) -> PullApartResult:
    """Press at ``pads_xy`` on ``start`` (a ridge between them), pull apart along x, lift."""
    pads = np.column_stack([pads_xy[:, :2], [LANDING_Z_M, LANDING_Z_M]])
    press = ArmCommand(fz=fz_n)
    order = np.argsort(pads[:, 0])
    speeds = np.zeros(2)
    speeds[order] = (-DRAG_SPEED_M_S, DRAG_SPEED_M_S)
    phases = [
        Phase(press, press, 0.3, "press"),
        Phase(
            ArmCommand(vx=speeds[0], fz=fz_n),
            ArmCommand(vx=speeds[1], fz=fz_n),
            duration_s,
            "pull",
        ),
        Phase(HOVER, HOVER, 0.5, "lifted"),
    ]
    trace = run(table, template, pads, phases, initial=start)
    return PullApartResult(
        band_before_m=band_height(start, pads_xy),
        band_after_m=band_height(trace.end, trace.pad_end),
        end=trace.end,
        strain=trace.strain,
    )
