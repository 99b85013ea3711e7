"""Fabric materials for the simulated table: validated parameters, presets and YAML loading.

A :class:`FabricMaterial` holds what the cloth solver needs, in SI units: thickness, areal
density, Young's modulus and Poisson ratio (from which the membrane and bending stiffnesses
follow), the Coulomb friction coefficients of the fabric against the table and against the
pressing pads, and a velocity damping rate.

Presets (:data:`MATERIAL_PRESETS`): ``"default"`` is the method's training fabric (0.32 mm,
0.21 kg/m², 21.81 MPa). The method reports only the *range* of its five generalisation fabrics
(thickness 0.23–0.40 mm, areal density 0.14–0.23 kg/m², Young's modulus 12.43–21.81 MPa, cotton
and polyester), so the five other presets are chosen to span that range: two at its ends and
three inside it. Their friction values are typical textbook values for cotton and polyester, not
measurements.

A YAML file holds the fields of :class:`FabricMaterial` as a mapping, e.g.::

    name: my_cotton
    thickness_m: 0.0003
    areal_density_kg_m2: 0.18
    youngs_modulus_pa: 1.6e7
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import yaml

YARN_BENDING_FACTOR = 0.02
"""Fabric bending rigidity as a fraction of a solid plate's ``E t³ / (12 (1 - ν²))``.

A woven or knitted fabric is an assembly of yarns that slide against each other when it bends,
so its bending rigidity (Kawabata KES-FB2 measurements: about 3e-7 N m for light knits to 1e-5
N m for shirting) is one to two orders of magnitude below that of a solid plate with the same
tensile modulus and thickness (6.5e-5 N m for the default fabric). With the plate value the
simulated panel cannot keep a wrinkle: a standing 3 cm ridge pushes its feet apart against
table friction and flattens within a second, which real fabric does not do. The factor was
chosen on the ridge a policy makes (two pads press 4 N at x = ±0.12 m, close 0.12 m, lift;
then press again and pull apart), 8 seeds each on ``default``, ``polyester_medium`` and
``cotton_heavy``: with 0.05 the ridge collapsed after the lift in 13 of 30 runs; with 0.02 it
stood in 24 of 24 and pulling apart flattened it between the pads in 17 of 24 (the rest kept a
6–19 mm wrinkle); with 0.01 pulling apart flattened it in only about a third. (The coarse
mesh, ~21 mm edges, also resists a tight fold more than the continuum does.) ``0.02`` puts the
presets at 0.28e-6 to 2.6e-6 N m, T-shirt jersey to light shirting. ``python -m benchmarks
fidelity`` re-runs these ridge experiments; the README has their rates on today's solver.
"""


@dataclass(frozen=True)
class FabricMaterial:
    """Physical parameters of a fabric panel (SI units).

    Attributes:
        name: label for messages and logs.
        thickness_m: fabric thickness ``t``, m.
        areal_density_kg_m2: mass per area ``ρ_A``, kg/m².
        youngs_modulus_pa: in-plane Young's modulus ``E``, Pa.
        poisson_ratio: Poisson ratio ``ν`` in [0, 0.5).
        bending_stiffness_nm: bending stiffness ``D``, N m; ``None`` derives
            ``YARN_BENDING_FACTOR · E t³ / (12 (1 - ν²))`` (set after construction, so it always
            holds a number; see :data:`YARN_BENDING_FACTOR`).
        table_static_friction: fabric–table static Coulomb coefficient ``μ_t,s``.
        table_kinetic_friction: fabric–table kinetic coefficient ``μ_t,k`` <= ``μ_t,s``.
        pad_static_friction: pad–fabric static coefficient ``μ_p,s``.
        pad_kinetic_friction: pad–fabric kinetic coefficient ``μ_p,k`` <= ``μ_p,s``.
        damping_per_s: linear velocity damping rate (air drag and internal losses), 1/s.
    """

    name: str = "custom"
    thickness_m: float = 0.32e-3
    areal_density_kg_m2: float = 0.21
    youngs_modulus_pa: float = 21.81e6
    poisson_ratio: float = 0.3
    bending_stiffness_nm: float | None = None
    table_static_friction: float = 0.5
    table_kinetic_friction: float = 0.4
    pad_static_friction: float = 1.0
    pad_kinetic_friction: float = 0.9
    damping_per_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("thickness_m", "areal_density_kg_m2", "youngs_modulus_pa"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
        if not 0.0 <= self.poisson_ratio < 0.5:
            raise ValueError(f"poisson_ratio must lie in [0, 0.5), got {self.poisson_ratio}")
        for name in (
            "table_static_friction",
            "table_kinetic_friction",
            "pad_static_friction",
            "pad_kinetic_friction",
            "damping_per_s",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if self.table_kinetic_friction > self.table_static_friction:
            raise ValueError(
                "table_kinetic_friction must be <= table_static_friction, got "
                f"{self.table_kinetic_friction} > {self.table_static_friction}"
            )
        if self.pad_kinetic_friction > self.pad_static_friction:
            raise ValueError(
                "pad_kinetic_friction must be <= pad_static_friction, got "
                f"{self.pad_kinetic_friction} > {self.pad_static_friction}"
            )
        if self.bending_stiffness_nm is None:
            plate = (
                YARN_BENDING_FACTOR
                * self.youngs_modulus_pa
                * self.thickness_m**3
                / (12.0 * (1.0 - self.poisson_ratio**2))
            )
            object.__setattr__(self, "bending_stiffness_nm", float(plate))
        elif not (math.isfinite(self.bending_stiffness_nm) and self.bending_stiffness_nm > 0):
            raise ValueError(f"bending_stiffness_nm must be > 0, got {self.bending_stiffness_nm}")

    @property
    def membrane_stiffness_n_m(self) -> float:
        """In-plane stretch stiffness ``E t``, N/m."""
        return self.youngs_modulus_pa * self.thickness_m

    @property
    def slip_threshold_ratio(self) -> float:
        """``μ_t,s / (μ_p,s - μ_t,s)``: pressing force per newton of panel weight to drag it.

        See :meth:`drag_force_threshold`; ``inf`` when the pad grips no better than the table.
        """
        return _ratio(self.table_static_friction, self.pad_static_friction)

    def drag_force_threshold(self, panel_weight_n: float, sliding: bool = False) -> float:
        """Smallest pressing force ``F*`` with which one pad drags the whole panel along, N.

        A pad pressing with ``F_z`` can pull the patch under it with at most ``μ_p,s F_z``
        before it slips over the fabric. The patch is pressed onto the table with ``F_z`` plus
        its own weight, and it can only travel with the pad if the rest of the panel (weight
        ``W`` in all: the panel's resistance) slides too, so from rest the pad must overcome the
        table's static friction ``μ_t,s (F_z + W)``:

            μ_p,s F_z >= μ_t,s (F_z + W)   <=>   F_z >= F* = μ_t,s W / (μ_p,s - μ_t,s).

        Once the panel slides, the table resists with its kinetic coefficient, so keeping it
        going takes only ``F_k = μ_t,k W / (μ_p,s - μ_t,k)`` (``sliding=True``). Above ``F*``
        the fabric under the pad moves with it; below ``F_k`` the pad slips over the panel,
        which stays (up to the elastic give of the fabric next to the pad); in between the pad
        stick-slips and the panel creeps after it by a part of its travel, more the closer to
        ``F*``. When the pad grips no better than the table a pad never drags (``inf``). For
        the default material (``μ_t,s = 0.5``, ``μ_t,k = 0.4``, ``μ_p,s = 1``) and the default
        0.188 m² panel (``W = 0.39 N``): ``F* = W = 0.39 N`` and ``F_k = 0.26 N``; the pads
        press with several newtons, far above both.

        Args:
            panel_weight_n: weight ``W`` of the panel, N.
            sliding: the threshold ``F_k`` that keeps an already sliding panel going.
        """
        if panel_weight_n < 0:
            raise ValueError(f"panel_weight_n must be >= 0, got {panel_weight_n}")
        if sliding:
            return _ratio(self.table_kinetic_friction, self.pad_static_friction) * panel_weight_n
        return self.slip_threshold_ratio * panel_weight_n

    @classmethod
    def from_yaml(cls, path: str | Path) -> FabricMaterial:
        """Load a material from a YAML mapping of its fields.

        Raises:
            FileNotFoundError: the file does not exist.
            ValueError: the file is not a mapping, names an unknown field, or a value is invalid;
                the message names the file.
        """
        path = Path(path)
        if not path.is_file():
            raise FileNotFoundError(f"material file {path} does not exist")
        try:
            data = yaml.safe_load(path.read_text())
        except yaml.YAMLError as error:
            raise ValueError(f"material file {path} is not valid YAML: {error}") from error
        if not isinstance(data, dict):
            raise ValueError(
                f"material file {path} must hold a mapping of fields, got {type(data).__name__}"
            )
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(
                f"material file {path}: unknown fields {unknown}; known: {sorted(known)}"
            )
        data.setdefault("name", path.stem)
        for key, value in data.items():
            if key != "name" and isinstance(value, str):
                data[key] = _number(value, key, path)
        try:
            return cls(**data)
        except (TypeError, ValueError) as error:
            raise ValueError(f"material file {path}: {error}") from error


def _number(text: str, field: str, path: Path) -> float:
    """A numeric field written as text (YAML 1.1 reads ``2.0e7``, no exponent sign, as text)."""
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"material file {path}: {field} must be a number, got {text!r}") from None


def _ratio(table_friction: float, pad_friction: float) -> float:
    margin = pad_friction - table_friction
    return math.inf if margin <= 0 else table_friction / margin


MATERIAL_PRESETS: dict[str, FabricMaterial] = {
    "default": FabricMaterial("default", 0.32e-3, 0.21, 21.81e6),
    "cotton_light": FabricMaterial("cotton_light", 0.23e-3, 0.14, 12.43e6),
    "polyester_thin": FabricMaterial(
        "polyester_thin",
        0.26e-3,
        0.16,
        14.5e6,
        table_static_friction=0.4,
        table_kinetic_friction=0.32,
    ),
    "cotton_medium": FabricMaterial("cotton_medium", 0.30e-3, 0.18, 16.8e6),
    "polyester_medium": FabricMaterial(
        "polyester_medium",
        0.35e-3,
        0.20,
        19.2e6,
        table_static_friction=0.4,
        table_kinetic_friction=0.32,
    ),
    "cotton_heavy": FabricMaterial("cotton_heavy", 0.40e-3, 0.23, 21.81e6),
}


def load_material(name_or_path: str | Path | FabricMaterial) -> FabricMaterial:
    """A preset by name, a material from a YAML file, or a material passed through.

    Raises:
        ValueError: neither a preset name nor an existing ``.yaml``/``.yml`` file; the message
            lists the presets.
    """
    if isinstance(name_or_path, FabricMaterial):
        return name_or_path
    key = str(name_or_path)
    if key in MATERIAL_PRESETS:
        return MATERIAL_PRESETS[key]
    path = Path(key)
    if path.suffix in (".yaml", ".yml"):
        return FabricMaterial.from_yaml(path)
    raise ValueError(
        f"unknown material {key!r}: give a preset ({', '.join(MATERIAL_PRESETS)}) or a .yaml file"
    )
