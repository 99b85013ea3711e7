"""XPBD cloth of a template mesh on a table: the solver behind :mod:`hardware.sim.physics`.

The panel is the template's triangle mesh with lumped vertex masses (areal density times a third of
each adjacent triangle). Each substep of length ``h`` (small-step XPBD, Macklin et al. 2019:
several short substeps of few iterations converge better than one long step of many):

1. predict ``x = x + h v`` after gravity and velocity damping; pinned vertices jump to their
   kinematic targets; the vertices pressed under a pad in the previous substep (its *patch*)
   are kinematic during the solve: carried by the pad if it gripped them, else moving on with
   their own velocity (step 3 decides again whether the pad can hold them);
2. ``iterations`` Gauss–Seidel sweeps (fixed order, so results are bit-identical for equal
   inputs; constraints ordered by a greedy colouring for speed) over

   * **stretch and shear**: a distance constraint per template edge. Triangulated edges carry
     both; the compliance ``α_e = L² / (E t A_e)`` makes a strip of area ``A_e`` (a third of the
     triangles next to the edge) obey ``σ = E ε``. A shortened edge is ``compression_ratio``
     times as stiff: fabric buckles at a scale far below the mesh's edges, and an edge that
     crosses a fold tighter than the mesh can bend must shorten; at full stiffness that
     shortening stores energy that throws a ridge flat the moment the pads let go;
   * **bending**: the isometric (quadratic) bending model of Bergou et al. 2006 on every interior
     edge stencil: the linear vector constraint ``C = sqrt(3 / (A_0 + A_1)) Σ_k K_k x_k`` (cotangent
     weights ``K``, zero on the flat template) with energy ``D/2 |C|²`` and compliance ``1/D``,
     projected once per substep (the first sweep): that is exact single-iteration XPBD, while
     further sweeps without a multiplier would stiffen this soft constraint;
   * **self-collision**: vertex–vertex repulsion to a distance ``r`` (about half an edge, so a
     layer cannot slip between the vertices of another one) between candidate pairs found by a
     sweep-and-prune on x within ``r`` plus a margin, rebuilt once a vertex has moved half the
     margin (so no pair is missed); a pair is never pushed beyond its flat rest distance;
   * **pads**: a vertex inside a pad's body (a cylinder standing on the pad's bottom face, less
     the fabric thickness) leaves it the shorter way: down below the bottom face, or sideways
     through the wall (so a ridge next to a pad is pushed aside, not swallowed under it);
   * **table**: ``z >= f_i``. Vertex positions are the fabric's mid-surface and rest *on* the
     table plane, so a flat panel coincides with the flat target mesh up to a per-vertex
     roughness ``0 <= f_i < roughness`` (a fraction of a millimetre: the weave and the table are
     not ideally flat). The roughness matters: a perfectly planar sheet under in-plane compression
     has no out-of-plane force at all, so it would never buckle into a wrinkle; the tilt it gives
     the edges lets the compressive force lift the fabric once it exceeds the fabric's weight.
     The thickness only offsets a pressing pad's bottom face;

3. Coulomb friction on the substep displacement ``d`` of every vertex touching the table, as
   position-level impulses with the vertex's "force scale" ``m / h²``: static friction cancels
   ``d`` while ``m |d| / h² <= μ_s N``, otherwise kinetic friction shortens it by ``μ_k N h² / m``.
   ``N`` is the table's normal force, ``m / h²`` times the table's correction during the
   substep (its weight at rest, more when the fabric lands or is pushed down), plus, under a
   pressing pad, the vertex's share of the pad's contact force (by mass, i.e. by area).
   The vertices under a pressing pad are sandwiched between the pad's rigid face and the table,
   so they move as one patch (per vertex, neighbours would be torn apart as one sticks and the
   next slips): the patch sticks to the pad if the pad's static friction can supply the force
   and yaw torque (a disc under uniform pressure holds ``2/3 R μ F``) that moving with the pad
   needs (the patch's inertia and internal forces plus the table's kinetic friction), else it
   sticks to the table if the table can hold it against the pad's kinetic friction, else it
   slides under both kinetic forces (the table's opposing the motion the other forces drive).
   The patch's vertices were kinematic in the solve, so their internal forces are read from
   the multipliers of their edges, ``-λ ∇C / h²``, plus those of the strain limit in the
   previous substep (step 4: the limit pulls the rest of the panel along, and without its
   share the pad would drag the panel for free; with it the slip threshold holds at two
   substeps per tick as well as at four); making them kinematic lets the pad's pull reach the
   rest of the panel at full strength instead of half of it being undone by the pad every
   substep. The pad friction forces are summed into the pad's reaction (force and yaw torque
   on the pad).
4. **strain limiting** (Provot 1995): up to ``limit_sweeps`` Gauss–Seidel sweeps of the hard
   constraint ``L <= (1 + s) L_0`` over every edge (stopping at a sweep that found none too
   long), then ``z >= f_i`` once more. XPBD's stretch stiffness is bounded by about ``m / h²``
   per vertex, far below a fabric's ``E t``, so without it a 4 N drag stretched the fabric next
   to the pad by several per cent where real fabric stretches by a fraction of one; woven and
   knitted fabrics stiffen sharply beyond a small strain, which the limit models. It comes
   after friction because an inextensible fabric slides rather than stretch, whatever static
   friction would hold, and after the pad contacts because an edge from under a pad to the
   fabric rising beside it must cut the pad's rim (the mesh cannot wrap around it) rather than
   stretch. The patch vertices a pad carries since the previous substep stay put; a patch the
   pad no longer grips slides with the rest. If an edge is still more than 1 % beyond its
   limit after the sweeps, fabric is held taut between carried patches (two pads pulled
   apart on a flat panel): the sweeps run again with the patches free, so the taut fabric
   pulls them back and they slip under their pads instead of the fabric stretching (a smaller
   excess is the sweeps' unfinished work along a long chain, which the next substep goes on
   with);
5. ``v = (x - x_prev) / h``.

Everything runs in ``numba.njit(cache=True)`` kernels on plain arrays; :class:`ClothModel` holds
the static arrays and :func:`cloth_substep` advances one substep.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from hardware.interfaces import PanelGeometry
from hardware.pad_law import pad_wrench
from hardware.sim.materials import FabricMaterial

GRAVITY_M_S2 = 9.81
TABLE_CONTACT_TOLERANCE_M = 1e-6  # a vertex this close to z = 0 touches the table
_TINY = 1e-12
_LIMIT_SLACK = (1.0 + 1e-4) ** 2  # squared tolerance of the strain limit
# after the sweeps, an edge this much (squared) beyond its limit is held taut between carried
# patches; a smaller excess is the sweeps' unfinished work on a long chain (up to a pad's step)
_TAUT = (1.0 + 0.01) ** 2

# Columns of the pad arrays handed to the kernels.
PAD_X, PAD_Y, PAD_Z, PAD_YAW = 0, 1, 2, 3  # pose at the end of the substep (z: bottom face)
PAD_DX, PAD_DY, PAD_DYAW = 4, 5, 6  # motion during the substep
PAD_LOAD = 7  # pressing force the pad applies to the fabric, N (0: not pressing)
PAD_COLUMNS = 8


@dataclass(frozen=True)
class ClothModel:
    """Static arrays of the cloth built from a template and a material.

    Attributes:
        rest_positions: (N, 3) flat template vertices, m.
        mass: (N,) lumped vertex masses, kg.
        edges: (E, 2) template edges, reordered by colour (see :func:`_colour_order`).
        rest_lengths: (E,) edge rest lengths, m.
        edge_compliance: (E,) XPBD compliance of each edge, m/N.
        bend_stencils: (B, 4) vertex indices of the bending stencils (edge a, b; opposite c, d).
        bend_weights: (B, 4) weights ``sqrt(3 / (A_0 + A_1)) K_k`` of the bending constraint, 1/m.
        bend_compliance: compliance ``1 / D`` of the bending constraints, 1/(N m).
        collision_radius: self-collision distance ``r``, m.
        material: the material the arrays were built from.
    """

    rest_positions: np.ndarray
    mass: np.ndarray
    edges: np.ndarray
    rest_lengths: np.ndarray
    edge_compliance: np.ndarray
    bend_stencils: np.ndarray
    bend_weights: np.ndarray
    bend_compliance: float
    collision_radius: float
    material: FabricMaterial

    @classmethod
    def build(
        cls,
        template: PanelGeometry,
        material: FabricMaterial,
        collision_radius: float | None = None,
    ) -> ClothModel:
        """Build the arrays for ``template`` made of ``material``.

        Args:
            template: the panel's template mesh (flat, z = 0).
            material: fabric parameters.
            collision_radius: self-collision distance, m; ``None`` uses 0.55 mean edge lengths.
        """
        vertices = np.ascontiguousarray(template.vertices, dtype=np.float64)
        faces = np.asarray(template.faces, dtype=np.int64)
        edges = np.ascontiguousarray(template.edges, dtype=np.int64)
        rest = np.linalg.norm(vertices[edges[:, 1]] - vertices[edges[:, 0]], axis=1)
        corners = vertices[faces]
        face_areas = 0.5 * np.linalg.norm(
            np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1
        )
        mass = np.zeros(len(vertices))
        np.add.at(mass, faces.reshape(-1), np.repeat(face_areas / 3.0, 3))
        mass *= material.areal_density_kg_m2
        if np.any(mass <= 0):
            raise ValueError("every template vertex must belong to a triangle of positive area")

        edge_index = {(int(a), int(b)): k for k, (a, b) in enumerate(edges)}
        edge_area = np.zeros(len(edges))
        edge_faces: dict[int, list[tuple[int, int]]] = {}
        for f, tri in enumerate(faces):
            for k in range(3):
                a, b, opposite = int(tri[k]), int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
                e = edge_index[(min(a, b), max(a, b))]
                edge_area[e] += face_areas[f] / 3.0
                edge_faces.setdefault(e, []).append((opposite, f))
        compliance = rest**2 / (material.membrane_stiffness_n_m * edge_area)

        stencils, weights = [], []
        for e, adjacent in edge_faces.items():
            if len(adjacent) != 2:
                continue
            a, b = edges[e]
            (c, f0), (d, f1) = adjacent
            stencils.append((a, b, c, d))
            weights.append(
                _isometric_bending_weights(vertices[[a, b, c, d]], face_areas[f0] + face_areas[f1])
            )
        stencils = np.asarray(stencils, dtype=np.int64).reshape(-1, 4)
        weights = np.asarray(weights, dtype=np.float64).reshape(-1, 4)
        edge_order = _colour_order(edges)
        bend_order = _colour_order(stencils)
        if collision_radius is None:
            collision_radius = 0.55 * float(rest.mean())
        if not collision_radius > 0:
            raise ValueError(f"collision_radius must be > 0 m, got {collision_radius}")
        return cls(
            rest_positions=vertices,
            mass=mass,
            edges=np.ascontiguousarray(edges[edge_order]),
            rest_lengths=np.ascontiguousarray(rest[edge_order]),
            edge_compliance=np.ascontiguousarray(compliance[edge_order]),
            bend_stencils=np.ascontiguousarray(stencils[bend_order]),
            bend_weights=np.ascontiguousarray(weights[bend_order]),
            bend_compliance=1.0 / float(material.bending_stiffness_nm),
            collision_radius=float(collision_radius),
            material=material,
        )

    @property
    def n_vertices(self) -> int:
        """Number of vertices N."""
        return len(self.mass)

    @property
    def total_mass(self) -> float:
        """Mass of the panel, kg."""
        return float(self.mass.sum())

    def energy(
        self, positions: np.ndarray, velocities: np.ndarray, compression_ratio: float = 1.0
    ) -> float:
        """Total mechanical energy: kinetic + gravity + stretch + bending, J.

        Args:
            positions: (N, 3) vertex positions, m.
            velocities: (N, 3) vertex velocities, m/s.
            compression_ratio: stiffness of a shortened edge as a fraction of its stretch
                stiffness.
        """
        return float(
            _energy(
                positions,
                velocities,
                self.mass,
                self.edges,
                self.rest_lengths,
                self.edge_compliance,
                compression_ratio,
                self.bend_stencils,
                self.bend_weights,
                self.bend_compliance,
                GRAVITY_M_S2,
            )
        )


def _colour_order(groups: np.ndarray) -> np.ndarray:
    """Order of constraints grouped by a greedy colouring: no two in a colour share a vertex.

    Gauss–Seidel in this order gives the same kind of solver, but consecutive constraints are
    independent, which lets the CPU overlap them (about twice as fast here).
    """
    used: list[set[int]] = []
    colours = np.zeros(len(groups), dtype=np.int64)
    for k, group in enumerate(groups):
        members = [int(v) for v in group]
        colour = 0
        while colour < len(used) and any(v in used[colour] for v in members):
            colour += 1
        if colour == len(used):
            used.append(set())
        used[colour].update(members)
        colours[k] = colour
    return np.argsort(colours, kind="stable")


def _isometric_bending_weights(x: np.ndarray, area_sum: float) -> np.ndarray:
    """Bergou et al. 2006 cotangent weights of stencil (a, b | c, d), scaled by sqrt(3 / area)."""

    def cot(u: np.ndarray, v: np.ndarray) -> float:
        return float(np.dot(u, v) / max(np.linalg.norm(np.cross(u, v)), _TINY))

    e0, e1, e2 = x[1] - x[0], x[2] - x[0], x[3] - x[0]
    e3, e4 = x[2] - x[1], x[3] - x[1]
    c01, c02 = cot(e0, e1), cot(e0, e2)
    c03, c04 = cot(-e0, e3), cot(-e0, e4)
    k = np.array([c03 + c04, c01 + c02, -c01 - c03, -c02 - c04])
    return np.sqrt(3.0 / area_sum) * k


_JIT = {"cache": True, "fastmath": True, "error_model": "numpy", "nogil": True}


@numba.njit(**_JIT)
def _solve_edges(x, w, edges, rest_lengths, edge_alpha, lam):
    for e in range(edges.shape[0]):
        i = edges[e, 0]
        j = edges[e, 1]
        wi = w[i]
        wj = w[j]
        wsum = wi + wj
        if wsum == 0.0:
            continue
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        if length < _TINY:
            continue
        c = length - rest_lengths[e]
        # the shortening compliance is the larger (compression_ratio <= 1): a max, not a branch on
        # stretched or shortened, which is a coin flip the CPU would mispredict
        alpha = max(edge_alpha[e, 0], edge_alpha[e, 1] * (c < 0.0))
        s = -(c + alpha * lam[e]) / ((wsum + alpha) * length)  # the multiplier's step / length
        lam[e] += s * length
        sx = s * dx
        sy = s * dy
        sz = s * dz
        x[i, 0] -= wi * sx
        x[i, 1] -= wi * sy
        x[i, 2] -= wi * sz
        x[j, 0] += wj * sx
        x[j, 1] += wj * sy
        x[j, 2] += wj * sz


@numba.njit(**_JIT)
def _limit_stretch(x, w, edges, longest, sweeps, limit_lam):
    """Strain limiting: up to ``sweeps`` Gauss–Seidel sweeps of ``L <= longest``.

    Stops early after a sweep that found every edge within its limit, give or take 1e-4 of it
    (an edge projected exactly to its limit comes out a rounding error longer or shorter).
    Returns the largest ``(L / longest)²`` among the edges the last sweep projected (0 once it
    converged). Each edge's multiplier (in the convention of the stretch constraints' ``λ``) is
    added to ``limit_lam``, so the next substep can count the limit's force on the pressed patch.
    """
    worst = 0.0
    for _ in range(sweeps):
        projected = 0
        worst = 0.0
        for e in range(edges.shape[0]):
            i = edges[e, 0]
            j = edges[e, 1]
            dx = x[j, 0] - x[i, 0]
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            d2 = dx * dx + dy * dy + dz * dz
            bound = longest[e] * longest[e]
            if d2 <= bound * _LIMIT_SLACK:
                continue
            wsum = w[i] + w[j]
            if wsum == 0.0:
                continue
            worst = max(worst, d2 / bound)
            length = np.sqrt(d2)
            s = (length - longest[e]) / (wsum * length)
            limit_lam[e] -= s * length
            x[i, 0] += w[i] * s * dx
            x[i, 1] += w[i] * s * dy
            x[i, 2] += w[i] * s * dz
            x[j, 0] -= w[j] * s * dx
            x[j, 1] -= w[j] * s * dy
            x[j, 2] -= w[j] * s * dz
            projected += 1
        if projected == 0:
            break
    return worst


@numba.njit(**_JIT)
def _solve_bending(x, w, stencils, weights, alpha):
    for b in range(stencils.shape[0]):
        v0, v1, v2, v3 = stencils[b, 0], stencils[b, 1], stencils[b, 2], stencils[b, 3]
        k0, k1, k2, k3 = weights[b, 0], weights[b, 1], weights[b, 2], weights[b, 3]
        wk0, wk1, wk2, wk3 = w[v0] * k0, w[v1] * k1, w[v2] * k2, w[v3] * k3
        scale = 1.0 / (alpha + wk0 * k0 + wk1 * k1 + wk2 * k2 + wk3 * k3)
        for d in range(3):
            c = (k0 * x[v0, d] + k1 * x[v1, d] + k2 * x[v2, d] + k3 * x[v3, d]) * scale
            x[v0, d] -= wk0 * c
            x[v1, d] -= wk1 * c
            x[v2, d] -= wk2 * c
            x[v3, d] -= wk3 * c


@numba.njit(**_JIT)
def _solve_pairs(x, w, pairs, n_pairs, pair_distance):
    for p in range(n_pairs):
        i = pairs[p, 0]
        j = pairs[p, 1]
        wsum = w[i] + w[j]
        if wsum == 0.0:
            continue
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        d2 = dx * dx + dy * dy + dz * dz
        target = pair_distance[p]
        if d2 >= target * target or d2 < _TINY:
            continue
        dist = np.sqrt(d2)
        s = (dist - target) / (wsum * dist)
        x[i, 0] += w[i] * s * dx
        x[i, 1] += w[i] * s * dy
        x[i, 2] += w[i] * s * dz
        x[j, 0] -= w[j] * s * dx
        x[j, 1] -= w[j] * s * dy
        x[j, 2] -= w[j] * s * dz


@numba.njit(**_JIT)
def _solve_contacts(x, w, floor, pads, pad_radius, pad_height, thickness, push):
    for i in range(x.shape[0]):
        if w[i] == 0.0:
            continue
        for p in range(pads.shape[0]):
            rx = x[i, 0] - pads[p, PAD_X]
            ry = x[i, 1] - pads[p, PAD_Y]
            r2 = rx * rx + ry * ry
            if r2 > pad_radius * pad_radius:
                continue
            ceiling = max(pads[p, PAD_Z] - thickness, floor[i])
            if ceiling < x[i, 2] < ceiling + pad_height:
                r = np.sqrt(r2)
                if pad_radius - r < x[i, 2] - ceiling and r > _TINY:
                    # nearer the side wall than the bottom face: out through the side
                    x[i, 0] = pads[p, PAD_X] + rx * pad_radius / r
                    x[i, 1] = pads[p, PAD_Y] + ry * pad_radius / r
                else:
                    x[i, 2] = ceiling
        if x[i, 2] < floor[i]:
            push[i] += floor[i] - x[i, 2]
            x[i, 2] = floor[i]


@numba.njit(**_JIT)
def build_collision_pairs(x, rest_positions, search_radius, contact_radius, pairs, pair_distance):
    """Candidate self-collision pairs: vertices closer than ``search_radius`` now.

    Sweep-and-prune on x. Each pair's contact distance is ``min(contact_radius, flat rest
    distance)``. Fills ``pairs`` (P_max, 2) and ``pair_distance`` (P_max,) and returns the count
    (pairs beyond the capacity are dropped).
    """
    n = x.shape[0]
    order = np.argsort(x[:, 0], kind="mergesort")
    count = 0
    r2 = search_radius * search_radius
    for a in range(n):
        i = order[a]
        for b in range(a + 1, n):
            j = order[b]
            dx = x[j, 0] - x[i, 0]
            if dx > search_radius:
                break
            dy = x[j, 1] - x[i, 1]
            dz = x[j, 2] - x[i, 2]
            if dx * dx + dy * dy + dz * dz < r2 and count < pairs.shape[0]:
                rx = rest_positions[j, 0] - rest_positions[i, 0]
                ry = rest_positions[j, 1] - rest_positions[i, 1]
                rest = np.sqrt(rx * rx + ry * ry)
                pairs[count, 0] = min(i, j)
                pairs[count, 1] = max(i, j)
                pair_distance[count] = min(contact_radius, rest)
                count += 1
    return count


@numba.njit(**_JIT)
def _carried(pads, p, x, y):
    """The xy step of a point at (x, y) carried by pad ``p`` over the substep (rotate, shift)."""
    cx = pads[p, PAD_X] - pads[p, PAD_DX]
    cy = pads[p, PAD_Y] - pads[p, PAD_DY]
    rx = x - cx
    ry = y - cy
    cs = np.cos(pads[p, PAD_DYAW])
    sn = np.sin(pads[p, PAD_DYAW])
    return cs * rx - sn * ry + pads[p, PAD_X] - x, sn * rx + cs * ry + pads[p, PAD_Y] - y


@numba.njit(**_JIT)
def _stuck_steps(x, stuck, edges, lam, limit_lam, mass, free_step):
    """Add the stretch forces on each stuck vertex, as a step ``h² F / m``, to ``free_step``.

    A stuck vertex took no part in the solve, so the multipliers ``λ`` of its edges hold the
    force it felt: ``F = -λ ∇C / h²`` (the ``h²`` cancels in the step). ``limit_lam`` adds the
    strain limit's multipliers of the previous substep: the limit pulls the rest of the panel
    along, so that force too passes through the patch.
    """
    for e in range(edges.shape[0]):
        i = edges[e, 0]
        j = edges[e, 1]
        if stuck[i] < 0 and stuck[j] < 0:
            continue
        dx = x[j, 0] - x[i, 0]
        dy = x[j, 1] - x[i, 1]
        dz = x[j, 2] - x[i, 2]
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        if length < _TINY:
            continue
        s = (lam[e] + limit_lam[e]) / length
        if stuck[i] >= 0:
            free_step[i, 0] -= s * dx / mass[i]
            free_step[i, 1] -= s * dy / mass[i]
        if stuck[j] >= 0:
            free_step[j, 0] += s * dx / mass[j]
            free_step[j, 1] += s * dy / mass[j]


@numba.njit(**_JIT)
def _moved_beyond(x, reference, distance):
    """Whether a vertex moved farther than ``distance`` from ``reference``."""
    limit = distance * distance
    for i in range(x.shape[0]):
        dx = x[i, 0] - reference[i, 0]
        dy = x[i, 1] - reference[i, 1]
        dz = x[i, 2] - reference[i, 2]
        if dx * dx + dy * dy + dz * dz > limit:
            return True
    return False


@numba.njit(**_JIT)
def _in_footprint(px, py, cx, cy, radius):
    dx = px - cx
    dy = py - cy
    return dx * dx + dy * dy <= radius * radius


@numba.njit(**_JIT)
def cloth_substep(
    x,
    x_prev,
    v,
    floor,
    mass,
    inv_mass,
    edges,
    rest_lengths,
    edge_alpha,
    bend_stencils,
    bend_weights,
    bend_compliance,
    pairs,
    n_pairs,
    pair_distance,
    pin_targets,
    pinned,
    stuck,
    grip,
    limit_lam,
    pads,
    pad_radius,
    pad_height,
    pad_reaction,
    h,
    iterations,
    longest_lengths,
    limit_sweeps,
    gravity,
    damping,
    thickness,
    mu_table_static,
    mu_table_kinetic,
    mu_pad_static,
    mu_pad_kinetic,
):
    """Advance the cloth by one substep of ``h`` seconds, in place.

    Args:
        x: (N, 3) positions (updated).
        x_prev: (N, 3) positions at the start of the substep (written).
        v: (N, 3) velocities (updated).
        floor: (N,) height at which each vertex rests on the table (its roughness), m.
        mass: (N,) vertex masses, kg.
        inv_mass: (N,) their inverses.
        edges: (E, 2) stretch constraints.
        rest_lengths: (E,) their rest lengths, m.
        edge_alpha: (E, 2) their compliances over ``h²`` while stretched (column 0) and while
            shortened (column 1, ``compression_ratio <= 1`` times as stiff, so never smaller), 1/kg.
        bend_stencils: (B, 4) bending stencils.
        bend_weights: (B, 4) their weights, 1/m.
        bend_compliance: bending compliance, 1/(N m).
        pairs: (P_max, 2) self-collision candidates.
        n_pairs: number of valid rows of ``pairs``.
        pair_distance: (P_max,) contact distance of each candidate, m.
        pin_targets: (N, 3) kinematic positions of pinned vertices at the end of the substep.
        pinned: (N,) bool, vertices moved kinematically.
        stuck: (N,) int, the pad each vertex was pressed under at the end of the previous
            substep, or -1 (updated).
        grip: (P,) bool, whether each pad carried its pressed patch in the previous substep
            (updated).
        limit_lam: (E,) the strain limit's multipliers in the previous substep (updated).
        pads: (P, PAD_COLUMNS) pad poses, substep motions and loads.
        pad_radius: pad disc radius, m.
        pad_height: pad body height, m.
        pad_reaction: (P, 3) accumulator of force (x, y) and yaw torque on each pad, N and N m;
            this substep's reaction is *added*.
        h: substep length, s.
        iterations: Gauss–Seidel sweeps.
        longest_lengths: (E,) longest length the strain-limiting sweeps leave each edge,
            ``(1 + s) L_0`` for the strain limit ``s``, m.
        limit_sweeps: strain-limiting sweeps after the solve (0: none).
        gravity: gravitational acceleration, m/s².
        damping: velocity damping rate, 1/s.
        thickness: fabric thickness, m.
        mu_table_static: fabric–table static coefficient.
        mu_table_kinetic: fabric–table kinetic coefficient.
        mu_pad_static: pad–fabric static coefficient.
        mu_pad_kinetic: pad–fabric kinetic coefficient.
    """
    n = x.shape[0]
    keep = max(0.0, 1.0 - damping * h)
    w = inv_mass.copy()
    free_step = np.zeros((n, 2))  # a stuck vertex's own (inertial) xy step
    any_stuck = False
    for i in range(n):
        x_prev[i, 0] = x[i, 0]
        x_prev[i, 1] = x[i, 1]
        x_prev[i, 2] = x[i, 2]
        if pinned[i]:
            stuck[i] = -1
            w[i] = 0.0
            x[i, 0] = pin_targets[i, 0]
            x[i, 1] = pin_targets[i, 1]
            x[i, 2] = pin_targets[i, 2]
            continue
        v[i, 2] -= gravity * h
        for k in range(3):
            v[i, k] *= keep
        p = stuck[i]
        if p >= pads.shape[0]:
            stuck[i] = p = -1
        if p >= 0:
            # pressed under pad p: kinematic during the solve, carried by the pad if it grips
            any_stuck = True
            w[i] = 0.0
            free_step[i, 0] = h * v[i, 0]
            free_step[i, 1] = h * v[i, 1]
            if grip[p]:
                mx, my = _carried(pads, p, x_prev[i, 0], x_prev[i, 1])
            else:
                mx, my = free_step[i, 0], free_step[i, 1]
            x[i, 0] += mx
            x[i, 1] += my
            continue
        for k in range(3):
            x[i, k] += h * v[i, k]

    h2 = h * h
    lam = np.zeros(edges.shape[0])
    push = np.zeros(x.shape[0])
    for iteration in range(iterations):
        _solve_edges(x, w, edges, rest_lengths, edge_alpha, lam)
        if iteration == 0:
            _solve_bending(x, w, bend_stencils, bend_weights, bend_compliance / h2)
        _solve_pairs(x, w, pairs, n_pairs, pair_distance)
        _solve_contacts(x, w, floor, pads, pad_radius, pad_height, thickness, push)
    if any_stuck:
        _stuck_steps(x, stuck, edges, lam, limit_lam, mass, free_step)

    _friction(
        x,
        x_prev,
        floor,
        push,
        mass,
        pinned,
        stuck,
        grip,
        free_step,
        gravity,
        pads,
        pad_radius,
        thickness,
        pad_reaction,
        h2,
        mu_table_static,
        mu_table_kinetic,
        mu_pad_static,
        mu_pad_kinetic,
    )
    if limit_sweeps > 0:
        # the solve's w, but a patch its pad no longer grips slides freely: only vertices carried
        # by a pad since the last substep stay put
        for i in range(n):
            p = stuck[i]
            if w[i] == 0.0 and not pinned[i] and (p < 0 or not grip[p]):
                w[i] = inv_mass[i]
        limit_lam[:] = 0.0
        if _limit_stretch(x, w, edges, longest_lengths, limit_sweeps, limit_lam) > _TAUT:
            # fabric taut between patches the pads carry cannot be shortened: it pulls them
            # back, so they slip under their pads rather than stretch it
            for i in range(n):
                if w[i] == 0.0 and not pinned[i]:
                    w[i] = inv_mass[i]
            _limit_stretch(x, w, edges, longest_lengths, limit_sweeps, limit_lam)
        for i in range(n):
            x[i, 2] = max(x[i, 2], floor[i])
    inv_h = 1.0 / h
    for i in range(n):
        for k in range(3):
            v[i, k] = (x[i, k] - x_prev[i, k]) * inv_h


@numba.njit(**_JIT)
def _friction(
    x,
    x_prev,
    floor,
    push,
    mass,
    pinned,
    stuck,
    grip,
    free_step,
    gravity,
    pads,
    pad_radius,
    thickness,
    pad_reaction,
    h2,
    mu_ts,
    mu_tk,
    mu_ps,
    mu_pk,
):
    n = x.shape[0]
    holder = np.full(n, -1, dtype=np.int64)
    for i in range(n):
        if pinned[i] or x[i, 2] > floor[i] + TABLE_CONTACT_TOLERANCE_M:
            stuck[i] = -1
            continue
        for p in range(pads.shape[0]):
            if (
                pads[p, PAD_LOAD] <= 0.0
                or pads[p, PAD_Z] - thickness > floor[i] + TABLE_CONTACT_TOLERANCE_M
            ):
                continue
            if _in_footprint(x[i, 0], x[i, 1], pads[p, PAD_X], pads[p, PAD_Y], pad_radius):
                holder[i] = p
                break
        if holder[i] >= 0:
            continue
        scale = mass[i] / h2  # force per metre of substep displacement
        if stuck[i] >= 0:
            # the step it would have made on its own: inertia plus the constraint forces on it
            dx = free_step[i, 0]
            dy = free_step[i, 1]
            weight = mass[i] * gravity
        else:
            dx = x[i, 0] - x_prev[i, 0]
            dy = x[i, 1] - x_prev[i, 1]
            weight = scale * push[i]  # the table's normal force: weight, impacts and loads
        stuck[i] = -1
        d = np.sqrt(dx * dx + dy * dy)
        if scale * d <= mu_ts * weight:
            x[i, 0] = x_prev[i, 0]
            x[i, 1] = x_prev[i, 1]
        else:
            shrink = 1.0 - mu_tk * weight / (scale * d)
            x[i, 0] = x_prev[i, 0] + shrink * dx
            x[i, 1] = x_prev[i, 1] + shrink * dy
    for p in range(pads.shape[0]):
        _pressed_patch(
            p,
            holder,
            x,
            x_prev,
            push,
            mass,
            stuck,
            grip,
            free_step,
            gravity,
            pads,
            pad_radius,
            pad_reaction,
            h2,
            mu_ts,
            mu_tk,
            mu_ps,
            mu_pk,
        )


@numba.njit(**_JIT)
def _pressed_patch(
    p,
    holder,
    x,
    x_prev,
    push,
    mass,
    stuck,
    grip,
    free_step,
    gravity,
    pads,
    pad_radius,
    pad_reaction,
    h2,
    mu_ts,
    mu_tk,
    mu_ps,
    mu_pk,
):
    """Move the patch pressed between pad ``p`` and the table as one piece (see the module)."""
    total = 0.0  # patch mass
    weight = 0.0
    own_x = 0.0  # momentum of the patch's own step: sum of m s
    own_y = 0.0
    carry_x = 0.0  # sum of m c over the pad's carried steps c
    carry_y = 0.0
    need_x = 0.0  # force the pad must supply to carry the patch
    need_y = 0.0
    need_torque = 0.0
    members = 0
    for i in range(x.shape[0]):
        if holder[i] != p:
            continue
        members += 1
        if stuck[i] >= 0:
            sx, sy = free_step[i, 0], free_step[i, 1]
            weight += mass[i] * gravity
        else:
            sx, sy = x[i, 0] - x_prev[i, 0], x[i, 1] - x_prev[i, 1]
            weight += mass[i] / h2 * push[i]
        cx, cy = _carried(pads, p, x_prev[i, 0], x_prev[i, 1])
        total += mass[i]
        own_x += mass[i] * sx
        own_y += mass[i] * sy
        carry_x += mass[i] * cx
        carry_y += mass[i] * cy
        fx = mass[i] / h2 * (cx - sx)
        fy = mass[i] / h2 * (cy - sy)
        need_x += fx
        need_y += fy
        arm_x = x_prev[i, 0] + cx - pads[p, PAD_X]
        arm_y = x_prev[i, 1] + cy - pads[p, PAD_Y]
        need_torque += arm_x * fy - arm_y * fx
    if members == 0:
        grip[p] = False
        return
    load = pads[p, PAD_LOAD]
    normal = load + weight
    scale = total / h2
    mean_x, mean_y = own_x / total, own_y / total
    step_x, step_y = carry_x / total, carry_y / total
    pad_step = np.sqrt(step_x * step_x + step_y * step_y)
    ux = step_x / pad_step if pad_step > _TINY else 0.0
    uy = step_y / pad_step if pad_step > _TINY else 0.0

    # 1. stick to the pad: it supplies inertia + internal forces + the table's kinetic friction
    fx = need_x + mu_tk * normal * ux
    fy = need_y + mu_tk * normal * uy
    if pad_step <= _TINY:
        # a resting pad: the table holds first, the pad the rest
        need = np.sqrt(need_x * need_x + need_y * need_y)
        table_part = min(need, mu_ts * normal)
        fx = need_x * (1.0 - table_part / need) if need > _TINY else 0.0
        fy = need_y * (1.0 - table_part / need) if need > _TINY else 0.0
    grip_limit = mu_ps * load
    if (
        np.sqrt(fx * fx + fy * fy) <= grip_limit
        and abs(need_torque) <= 2.0 / 3.0 * pad_radius * grip_limit
    ):
        grip[p] = True
        torque = need_torque
        for i in range(x.shape[0]):
            if holder[i] == p:
                cx, cy = _carried(pads, p, x_prev[i, 0], x_prev[i, 1])
                x[i, 0] = x_prev[i, 0] + cx
                x[i, 1] = x_prev[i, 1] + cy
                stuck[i] = p
    else:
        grip[p] = False
        # 2. stick to the table while the pad slides over the patch
        gx = -scale * mean_x - mu_pk * load * ux
        gy = -scale * mean_y - mu_pk * load * uy
        if np.sqrt(gx * gx + gy * gy) <= mu_ts * normal:
            new_x, new_y = 0.0, 0.0
            fx = mu_pk * load * ux
            fy = mu_pk * load * uy
        else:
            # 3. slide under both kinetic forces
            rel_x = step_x - mean_x
            rel_y = step_y - mean_y
            rel = np.sqrt(rel_x * rel_x + rel_y * rel_y)
            fx = mu_pk * load * rel_x / rel if rel > _TINY else 0.0
            fy = mu_pk * load * rel_y / rel if rel > _TINY else 0.0
            # the table's kinetic friction opposes the motion the other forces drive
            drive_x = scale * mean_x + fx
            drive_y = scale * mean_y + fy
            drive = np.sqrt(drive_x * drive_x + drive_y * drive_y)
            left = max(0.0, 1.0 - mu_tk * normal / drive) if drive > _TINY else 0.0
            new_x = left * drive_x / scale
            new_y = left * drive_y / scale
        torque = 0.0
        for i in range(x.shape[0]):
            if holder[i] == p:
                x[i, 0] = x_prev[i, 0] + new_x
                x[i, 1] = x_prev[i, 1] + new_y
                stuck[i] = p
                torque += (x[i, 0] - pads[p, PAD_X]) * fy * mass[i] / total
                torque -= (x[i, 1] - pads[p, PAD_Y]) * fx * mass[i] / total
    pad_reaction[p, 0] -= fx
    pad_reaction[p, 1] -= fy
    pad_reaction[p, 2] -= torque


@numba.njit(**_JIT)
def _energy(x, v, mass, edges, rest, compliance, ratio, stencils, weights, bend_compl, gravity):
    total = 0.0
    for i in range(x.shape[0]):
        total += 0.5 * mass[i] * (v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2)
        total += mass[i] * gravity * x[i, 2]
    for e in range(edges.shape[0]):
        d = x[edges[e, 1]] - x[edges[e, 0]]
        c = np.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2) - rest[e]
        total += 0.5 * c * c / compliance[e] * (ratio if c < 0.0 else 1.0)
    for b in range(stencils.shape[0]):
        c = np.zeros(3)
        for k in range(4):
            c += weights[b, k] * x[stencils[b, k]]
        total += 0.5 * (c[0] ** 2 + c[1] ** 2 + c[2] ** 2) / bend_compl
    return total


@numba.njit(**_JIT)
def run_ticks(
    n_ticks,
    first_substep,
    total_substeps,
    substeps,
    tick,
    iterations,
    longest_lengths,
    limit_sweeps,
    x,
    x_prev,
    v,
    floor,
    mass,
    inv_mass,
    edges,
    rest_lengths,
    edge_alpha,
    bend_stencils,
    bend_weights,
    bend_compliance,
    rest_positions,
    pairs,
    pair_distance,
    counters,
    rebuilt_at,
    collision_radius,
    search_radius,
    rebuild_substeps,
    pinned,
    stuck,
    grip,
    limit_lam,
    pin_from,
    pin_to,
    pad_state,
    wrenches,
    active,
    law,
    gains,
    profiles,
    profile_range,
    profile_index,
    setpoints,
    desired,
    noise,
    hover_height,
    limit_flags,
    workspace_min,
    workspace_max,
    max_force,
    max_torque,
    pad_mass,
    pad_inertia,
    pad_radius,
    pad_height,
    contact_stiffness,
    contact_damping,
    gravity,
    damping,
    thickness,
    mu_ts,
    mu_tk,
    mu_ps,
    mu_pk,
):
    """Advance the pads and the cloth by ``n_ticks`` low-level ticks, in place.

    Each tick integrates the pads (semi-implicit Euler) under the given wrenches, the fabric's
    reaction and their contact force, clamps them to the workspace, then runs ``substeps`` cloth
    substeps with the pad poses interpolated across the tick, and finally updates each pad's
    contact force and reaction. ``pad_state`` rows are ``(x, y, z, yaw, ẋ, ẏ, ż, ω, F_contact,
    F_x, F_y, τ_z)``; ``limit_flags`` rows ``(workspace, force)`` are set when a limit is hit.
    With ``law`` each tick first computes the pads' ``wrenches`` with :func:`_law_wrenches`;
    without, the given ``wrenches`` hold for every tick. Pinned vertices move linearly from
    ``pin_from`` to ``pin_to`` over ``total_substeps``
    substeps, of which ``first_substep`` have already run. See :class:`FabricTablePhysics` for
    the remaining arguments, which mirror its configuration.
    """
    h = tick / substeps
    n_pads = 2 if active else 0
    pads = np.zeros((n_pads, PAD_COLUMNS))
    reaction = np.zeros((n_pads, 3))
    pin_targets = np.zeros_like(x)
    substep = first_substep
    for k in range(n_ticks):
        if law:
            _law_wrenches(
                k,
                tick,
                gains,
                profiles,
                profile_range,
                profile_index,
                setpoints,
                desired,
                noise,
                hover_height,
                pad_state,
                workspace_min,
                workspace_max,
                max_force,
                limit_flags,
                wrenches,
            )
        start = pad_state[:, 0:4].copy()
        for p in range(n_pads):
            _integrate_pad(
                pad_state[p],
                wrenches[p],
                limit_flags[p],
                tick,
                workspace_min,
                workspace_max,
                max_force,
                max_torque,
                pad_mass,
                pad_inertia,
            )
        reaction[:] = 0.0
        for s in range(substeps):
            f0 = s / substeps
            f1 = (s + 1) / substeps
            for p in range(n_pads):
                for k in range(4):
                    a = start[p, k] + f1 * (pad_state[p, k] - start[p, k])
                    b = start[p, k] + f0 * (pad_state[p, k] - start[p, k])
                    pads[p, k] = a
                    if k != 2:
                        pads[p, 4 + (k if k < 2 else 2)] = a - b
                pads[p, PAD_LOAD] = pad_state[p, 8]
            substep += 1
            frac = substep / total_substeps
            for i in range(x.shape[0]):
                if pinned[i]:
                    for k in range(3):
                        pin_targets[i, k] = pin_from[i, k] + frac * (pin_to[i, k] - pin_from[i, k])
            if counters[1] >= rebuild_substeps or _moved_beyond(
                x, rebuilt_at, 0.5 * (search_radius - collision_radius)
            ):
                counters[0] = build_collision_pairs(
                    x, rest_positions, search_radius, collision_radius, pairs, pair_distance
                )
                rebuilt_at[:] = x
                counters[1] = 0
            counters[1] += 1
            cloth_substep(
                x,
                x_prev,
                v,
                floor,
                mass,
                inv_mass,
                edges,
                rest_lengths,
                edge_alpha,
                bend_stencils,
                bend_weights,
                bend_compliance,
                pairs,
                counters[0],
                pair_distance,
                pin_targets,
                pinned,
                stuck,
                grip,
                limit_lam,
                pads,
                pad_radius,
                pad_height,
                reaction,
                h,
                iterations,
                longest_lengths,
                limit_sweeps,
                gravity,
                damping,
                thickness,
                mu_ts,
                mu_tk,
                mu_ps,
                mu_pk,
            )
        for p in range(n_pads):
            for k in range(3):
                pad_state[p, 9 + k] = reaction[p, k] / substeps
            pad_state[p, 8] = _contact_force(
                pad_state[p],
                x,
                floor,
                pinned,
                pad_radius,
                thickness,
                contact_stiffness,
                contact_damping,
            )


@numba.njit(cache=True, fastmath=False)  # explicit, or it inherits run_ticks's fast-math
def command_setpoints(
    k,
    tick,
    profiles,
    profile_range,
    profile_index,
    setpoints,
    desired,
    noise,
    hover_height,
    pad_state,
    low,
    high,
    max_force,
    limit_flags,
    setpoint_pose,
    setpoint_twist,
    forces,
):
    """Tick ``k``'s inputs of each pad's law: setpoint pose and twist, desired and measured force.

    Each pad's setpoint ``(x, y, yaw)`` advances by its twist (the next row of its profile, rows
    ``profile_range[p] = (start, count)`` of ``profiles``, holding the last), clamped to the
    workspace ``low``..``high`` (which sets ``limit_flags[p, 0]`` and stops that axis); its
    desired force is clipped to ``max_force`` (``limit_flags[p, 1]``); ``noise[k, p]`` is added
    to its measured contact force. Writes ``setpoint_pose[p]`` (z: ``hover_height``),
    ``setpoint_twist[p]`` and ``forces[p] = (desired, measured)``; the same arithmetic as plain
    Python, so a law run from Python gets exactly what the compiled one gets.
    """
    for p in range(setpoints.shape[0]):
        row = profile_range[p, 0] + min(profile_index[p], profile_range[p, 1] - 1)
        profile_index[p] += 1
        vx, vy, wz = profiles[row, 0], profiles[row, 1], profiles[row, 2]
        sx = setpoints[p, 0] + vx * tick
        sy = setpoints[p, 1] + vy * tick
        syaw = setpoints[p, 2] + wz * tick
        if not low[0] <= sx <= high[0]:
            sx, vx = min(max(sx, low[0]), high[0]), 0.0
            limit_flags[p, 0] = True
        if not low[1] <= sy <= high[1]:
            sy, vy = min(max(sy, low[1]), high[1]), 0.0
            limit_flags[p, 0] = True
        setpoints[p, 0], setpoints[p, 1], setpoints[p, 2] = sx, sy, syaw
        force = desired[p]
        if force > max_force:
            force = max_force
            limit_flags[p, 1] = True
        setpoint_pose[p, 0], setpoint_pose[p, 1] = sx, sy
        setpoint_pose[p, 2], setpoint_pose[p, 3] = hover_height, syaw
        setpoint_twist[p, 0], setpoint_twist[p, 1] = vx, vy
        setpoint_twist[p, 2], setpoint_twist[p, 3] = 0.0, wz
        forces[p, 0] = force
        forces[p, 1] = pad_state[p, 8] + noise[k, p]


@numba.njit(cache=True, fastmath=False)  # explicit, or it inherits run_ticks's fast-math
def _law_wrenches(
    k,
    tick,
    gains,
    profiles,
    profile_range,
    profile_index,
    setpoints,
    desired,
    noise,
    hover_height,
    pad_state,
    low,
    high,
    max_force,
    limit_flags,
    wrenches,
):
    """Tick ``k``'s wrench of each pad's :func:`~hardware.pad_law.pad_wrench`, into ``wrenches``.

    Its inputs are :func:`command_setpoints`'.
    """
    n = wrenches.shape[0]
    setpoint_pose = np.zeros((n, 4))
    setpoint_twist = np.zeros((n, 4))
    forces = np.zeros((n, 2))
    command_setpoints(
        k,
        tick,
        profiles,
        profile_range,
        profile_index,
        setpoints,
        desired,
        noise,
        hover_height,
        pad_state,
        low,
        high,
        max_force,
        limit_flags,
        setpoint_pose,
        setpoint_twist,
        forces,
    )
    for p in range(n):
        pad_wrench(
            gains[p],
            pad_state[p, 0:4],
            pad_state[p, 4:8],
            setpoint_pose[p],
            setpoint_twist[p],
            forces[p, 1],
            forces[p, 0],
            wrenches[p],
        )


@numba.njit(**_JIT)
def _integrate_pad(state, wrench, flags, dt, low, high, max_force, max_torque, mass, inertia):
    fx, fy, fz, tz = wrench[0], wrench[1], wrench[2], wrench[3]
    norm = np.sqrt(fx * fx + fy * fy + fz * fz)
    if norm > max_force:
        fx, fy, fz = fx * max_force / norm, fy * max_force / norm, fz * max_force / norm
        flags[1] = True
    if abs(tz) > max_torque:
        tz = max_torque if tz > 0 else -max_torque
        flags[1] = True
    state[4] += dt * (fx + state[9]) / mass
    state[5] += dt * (fy + state[10]) / mass
    state[6] += dt * (fz + state[8]) / mass
    state[7] += dt * (tz + state[11]) / inertia
    for k in range(4):
        state[k] += dt * state[4 + k]
    for k in range(3):
        if state[k] < low[k]:
            state[k] = low[k]
            state[4 + k] = max(state[4 + k], 0.0)
            flags[0] = True
        elif state[k] > high[k]:
            state[k] = high[k]
            state[4 + k] = min(state[4 + k], 0.0)
            flags[0] = True


@numba.njit(**_JIT)
def _contact_force(state, x, floor, pinned, radius, thickness, stiffness, damping):
    surface = 0.0
    r2 = radius * radius
    for i in range(x.shape[0]):
        if pinned[i] or x[i, 2] > floor[i] + thickness:
            continue
        dx = x[i, 0] - state[0]
        dy = x[i, 1] - state[1]
        if dx * dx + dy * dy <= r2:
            surface = thickness
            break
    depth = surface - state[2]
    if depth <= 0.0:
        return 0.0
    return max(0.0, stiffness * depth - damping * state[6])
