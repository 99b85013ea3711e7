"""The flat template registered to the fabric's silhouette: the pose of a flat panel, precisely.

A panel lying flat on the table is the template moved rigidly in the table plane, and its outline
fixes that pose. :class:`PlanarRegistration` finds it from the segmentation mask, starting from
the network's mesh, by Gauss–Newton over the planar pose ``(x, y, yaw)`` on two one-sided
signed distances (positive outside):

* every sample of the template's outline should lie inside the fabric's silhouette: its signed
  distance to the silhouette, read from a field computed per frame on a top-down grid of the
  table plane (the mask warped onto the plane through the camera's homography);
* every point of the silhouette's boundary should lie inside the template: its signed distance to
  the outline, read from a field computed once in the template frame.

Pads and arms only take fabric away from the silhouette, so the second term ignores them (their
edges lie inside the template), and outline samples under a pad, outside the image, or farther
from the silhouette than ``truncation_m`` (an arm in the way) are left out of the first. The fit
is accepted when the posed outline is covered by the silhouette and the silhouette lies inside
it (``min_coverage``, ``min_containment`` within ``tolerance_m``) and hardly any of the fabric's
points stand above the table (``max_raised``): a wrinkled panel pulls its outline in, and a ridge
inside the panel, which barely moves the outline, stands up. Then the estimate is the flat
template at that pose, with the heights of the network's raised vertices (its flatness stays the
network's: a fold under an arm hides from the registration as from the camera); otherwise the
network's mesh stands.

This is beyond the method, whose estimate is the network's mesh and its Chamfer refinement on
every frame: those keep the error of a flat panel at a few millimetres, which bounds how
precisely visual servoing can finish.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numba
import numpy as np

from hardware.interfaces import ArmState, RgbdFrame
from perception.template import TemplateMesh


@dataclass(frozen=True)
class PlanarRegistrationConfig:
    """Settings of :class:`PlanarRegistration`.

    Attributes:
        min_flatness: the network's ``Φ`` below which nothing is registered.
        cell_m: cell of the per-frame silhouette grid on the table plane, m.
        template_cell_m: cell of the template's signed-distance grid, m.
        outline_spacing_m: spacing of the samples along the template's outline, m.
        iterations: most Gauss–Newton iterations.
        truncation_m: outline samples farther outside the silhouette than this are left out
            (hidden by an arm, or not yet aligned), m.
        pad_margin_m: outline samples within a pad's radius plus this of its centre are left out, m.
        occluder_height_m: something not fabric this much nearer the camera than the table at an
            outline sample's pixel hides it (an arm), m.
        occluder_margin_m: an occluder this close to a sample (in the image, at the table's
            distance) hides it too: segmentation takes fabric off beside what hides it, m.
        tolerance_m: distance within which an outline sample counts as covered and a silhouette
            point as contained, m.
        min_coverage: fraction of the outline samples left in that must be covered.
        min_containment: fraction of the silhouette's boundary that must lie in the template.
        raised_height_m: fabric this high above the table counts as raised (it covers no outline
            sample), m.
        max_raised: the largest fraction of the fabric's area seen raised of a panel taken for
            flat (a ridge inside the panel barely moves its outline).
        max_shift_m: the most the registration may move the network's pose; farther is refused, m.
        max_turn_deg: the most it may turn it; more is refused, degrees.
    """

    min_flatness: float = 0.9
    cell_m: float = 0.002
    template_cell_m: float = 0.001
    outline_spacing_m: float = 0.002
    iterations: int = 20
    truncation_m: float = 0.01
    pad_margin_m: float = 0.01
    occluder_height_m: float = 0.01
    occluder_margin_m: float = 0.01
    tolerance_m: float = 0.003
    min_coverage: float = 0.75
    min_containment: float = 0.95
    raised_height_m: float = 0.005
    max_raised: float = 0.005
    max_shift_m: float = 0.03
    max_turn_deg: float = 10.0

    def __post_init__(self) -> None:
        for name in ("cell_m", "template_cell_m", "outline_spacing_m", "truncation_m"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0.0):
                raise ValueError(f"{name} must be finite and > 0, got {getattr(self, name)}")
        for name in (
            "pad_margin_m",
            "occluder_height_m",
            "occluder_margin_m",
            "tolerance_m",
            "max_shift_m",
            "max_turn_deg",
        ):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {getattr(self, name)}")
        for name in ("min_flatness", "min_coverage", "min_containment", "max_raised"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must lie in [0, 1], got {getattr(self, name)}")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise ValueError(f"iterations must be an integer >= 1, got {self.iterations!r}")


@dataclass(frozen=True)
class PlanarPose:
    """A planar rigid pose: ``p_world = R(yaw) p_template + (x, y)``."""

    x: float
    y: float
    yaw: float

    def rotation(self) -> np.ndarray:
        """(2, 2) rotation by ``yaw``."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.array([[c, -s], [s, c]])

    def apply(self, points: np.ndarray) -> np.ndarray:
        """(M, 2) template-frame points in Σw."""
        return points @ self.rotation().T + (self.x, self.y)

    def inverse_apply(self, points: np.ndarray) -> np.ndarray:
        """(M, 2) Σw points in the template frame."""
        return (points - (self.x, self.y)) @ self.rotation()


@dataclass(frozen=True)
class RegistrationResult:
    """One registration and its verdict.

    Attributes:
        pose: the registered pose of the template.
        start: the pose the registration started from (the network's mesh).
        coverage: fraction of the outline samples left in that the silhouette covers.
        containment: fraction of the silhouette's boundary inside the posed template.
        raised: fraction of the fabric's pixels seen standing above the table.
        accepted: whether the flat template at ``pose`` replaces the network's mesh.
        reason: why it was refused ("" when accepted).
    """

    pose: PlanarPose
    start: PlanarPose
    coverage: float
    containment: float
    raised: float
    accepted: bool
    reason: str = ""


@numba.njit(cache=True, nogil=True)
def _bilinear(values, origin, cell, outside, points):
    """Bilinear values and gradients of a grid at points; ``outside`` off the grid."""
    rows, columns = values.shape
    out = np.full(points.shape[0], outside)
    gradients = np.zeros((points.shape[0], 2))
    for k in range(points.shape[0]):
        gx = (points[k, 0] - origin[0]) / cell
        gy = (points[k, 1] - origin[1]) / cell
        c = int(np.floor(gx))
        r = int(np.floor(gy))
        if c < 0 or r < 0 or c >= columns - 1 or r >= rows - 1:
            continue
        fx = gx - c
        fy = gy - r
        v00 = values[r, c]
        v01 = values[r, c + 1]
        v10 = values[r + 1, c]
        v11 = values[r + 1, c + 1]
        top = v00 + fx * (v01 - v00)
        bottom = v10 + fx * (v11 - v10)
        out[k] = top + fy * (bottom - top)
        gradients[k, 0] = ((v01 - v00) * (1.0 - fy) + (v11 - v10) * fy) / cell
        gradients[k, 1] = (bottom - top) / cell
    return out, gradients


class _Field:
    """A signed-distance grid (cell centres at ``origin + (column, row) * cell``) and its lookup."""

    def __init__(self, values: np.ndarray, origin: np.ndarray, cell: float) -> None:
        self.values = np.ascontiguousarray(values, dtype=np.float64)
        self.origin = np.asarray(origin, dtype=np.float64)
        self.cell = float(cell)
        self.outside = float(values.max())

    @classmethod
    def of_mask(cls, inside: np.ndarray, origin: np.ndarray, cell: float, exact: bool) -> _Field:
        """Signed distance (m, positive outside) to the boundary of a 0/1 ``uint8`` mask.

        Args:
            inside: the mask.
            origin: Σ coordinates of the centre of cell (0, 0).
            cell: the cell's edge, m.
            exact: measure inside distances too; else every inside cell is half a cell inside
                (enough where only distances outside are used).
        """
        # cell centres lie half a cell from a boundary between cells
        outside = cv2.distanceTransform(1 - inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) - 0.5
        if exact:
            within = 0.5 - cv2.distanceTransform(inside, cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        else:
            within = np.float32(-0.5)
        return cls(np.where(inside > 0, within, outside) * cell, origin, cell)

    def sample(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bilinear values (M,) and gradients (M, 2) at (M, 2) points; far outside off the grid."""
        return _bilinear(self.values, self.origin, self.cell, self.outside, points)


class _Occluders:
    """The nearest non-fabric depth around each pixel near the outline: what could hide it."""

    def __init__(
        self,
        frame: RgbdFrame,
        mask: np.ndarray,
        homography: np.ndarray,
        outline_world: np.ndarray,
        config: PlanarRegistrationConfig,
    ) -> None:
        pixels = np.column_stack([outline_world, np.ones(len(outline_world))]) @ homography.T
        depth = float(np.median(pixels[:, 2]))
        radius = int(np.ceil(config.occluder_margin_m * frame.intrinsics.fx / max(depth, 1e-6)))
        reach = radius + int(np.ceil(config.max_shift_m * frame.intrinsics.fx / max(depth, 1e-6)))
        with np.errstate(divide="ignore", invalid="ignore"):
            uv = pixels[:, :2] / pixels[:, 2:]
        height, width = mask.shape
        low = np.clip(np.floor(np.nanmin(uv, axis=0)) - reach, 0, [width, height]).astype(int)
        high = np.clip(np.ceil(np.nanmax(uv, axis=0)) + reach + 1, 0, [width, height]).astype(int)
        self.low = low
        window = (slice(low[1], high[1]), slice(low[0], high[0]))
        seen = np.asarray(frame.depth, dtype=np.float32)[window]
        # fabric hides nothing; no return may be anything
        seen = np.where(mask[window], np.float32(np.inf), seen)
        kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        self.nearest = cv2.erode(seen, kernel) if seen.size else seen
        self.clearance = config.occluder_height_m

    def hide(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Whether something stands in front of the table near pixels (u, v) at plane ``depth``."""
        rows = v.astype(np.int64) - self.low[1]
        columns = u.astype(np.int64) - self.low[0]
        inside = (rows >= 0) & (columns >= 0)
        inside &= (rows < self.nearest.shape[0]) & (columns < self.nearest.shape[1])
        hidden = np.ones(len(u), dtype=bool)  # beyond the window: the look was too far off
        nearest = self.nearest[rows[inside], columns[inside]]
        hidden[inside] = nearest < depth[inside] - self.clearance
        return hidden


def _outline_samples(outline: np.ndarray, spacing: float) -> np.ndarray:
    """(S, 2) points along the closed polygon ``outline``, about ``spacing`` apart."""
    ends = np.roll(outline, -1, axis=0)
    samples = []
    for start, end in zip(outline, ends, strict=True):
        count = max(1, int(np.ceil(np.linalg.norm(end - start) / spacing)))
        t = np.arange(count)[:, None] / count
        samples.append(start + t * (end - start))
    return np.concatenate(samples)


def _template_field(outline: np.ndarray, cell: float, margin: float) -> _Field:
    low = outline.min(axis=0) - margin
    shape = np.ceil((outline.max(axis=0) + margin - low) / cell).astype(int) + 1
    inside = np.zeros((shape[1], shape[0]), dtype=np.uint8)
    shift = 4  # fractional bits: the polygon is filled to a sixteenth of a cell
    corners = np.round((outline - low) / cell * (1 << shift)).astype(np.int32)
    cv2.fillPoly(inside, [corners], 1, lineType=cv2.LINE_8, shift=shift)
    return _Field.of_mask(inside, low, cell, exact=True)


def rigid_pose_of(vertices_xy: np.ndarray, template_xy: np.ndarray) -> PlanarPose:
    """The planar pose that best maps ``template_xy`` onto ``vertices_xy`` (least squares)."""
    a_mean, b_mean = template_xy.mean(axis=0), vertices_xy.mean(axis=0)
    h = (template_xy - a_mean).T @ (vertices_xy - b_mean)
    yaw = np.arctan2(h[0, 1] - h[1, 0], h[0, 0] + h[1, 1])
    pose = PlanarPose(0.0, 0.0, float(yaw))
    shift = b_mean - pose.apply(a_mean[None])[0]
    return PlanarPose(float(shift[0]), float(shift[1]), float(yaw))


def _plane_homography(frame: RgbdFrame, height: float) -> np.ndarray:
    """(3, 3) homography from Σw points ``(x, y)`` on the plane ``z = height`` to pixels."""
    intrinsics = frame.intrinsics
    camera = np.array(
        [[intrinsics.fx, 0.0, intrinsics.cx], [0.0, intrinsics.fy, intrinsics.cy], [0, 0, 1.0]]
    )
    world_to_camera = np.linalg.inv(np.asarray(frame.camera_to_world, dtype=float))
    projection = camera @ world_to_camera[:3]
    homography = projection[:, [0, 1, 3]].copy()
    homography[:, 2] += projection[:, 2] * height
    return homography


def _lying_fabric(
    frame: RgbdFrame, mask: np.ndarray, height: float, raised_height_m: float
) -> tuple[np.ndarray, float]:
    """The mask less the fabric standing ``raised_height_m`` above the plane ``z = height``.

    Returns:
        That mask and the fraction of the fabric's pixels it leaves out.
    """
    left, top, width, rows = cv2.boundingRect(mask.astype(np.uint8))
    fabric = int(np.count_nonzero(mask))
    if fabric == 0:
        return mask, 0.0
    intrinsics = frame.intrinsics
    transform = np.asarray(frame.camera_to_world, dtype=float)
    u = (np.arange(left, left + width) - intrinsics.cx) / intrinsics.fx
    v = (np.arange(top, top + rows) - intrinsics.cy) / intrinsics.fy
    # a pixel's ray meets the plane at this depth along the optical axis
    rise = transform[2, 0] * u + transform[2, 1] * v[:, None] + transform[2, 2]
    with np.errstate(divide="ignore"):
        plane = (height - transform[2, 3]) / rise
    window = (slice(top, top + rows), slice(left, left + width))
    seen = np.asarray(frame.depth)[window]
    raised = mask[window] & (seen > 0.0) & (seen < plane - raised_height_m)
    raised = cv2.morphologyEx(raised.astype(np.uint8), cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))
    lying = mask.copy()
    lying[window] &= raised == 0
    return lying, float(np.count_nonzero(raised)) / fabric


class PlanarRegistration:
    """Registers the flat template to a frame's fabric mask (see the module docstring).

    Args:
        template: the panel template (its outline is registered).
        config: the settings.
        pad_radius_m: radius of the pads, m (outline samples under a pad are left out).
    """

    def __init__(
        self,
        template: TemplateMesh,
        config: PlanarRegistrationConfig | None = None,
        pad_radius_m: float = 0.04,
    ) -> None:
        self.config = config or PlanarRegistrationConfig()
        self.template = template
        self.pad_radius_m = pad_radius_m
        outline = np.asarray(template.outline, dtype=float)
        if len(outline) < 3:
            outline = template.vertices[template.boundary, :2]
        self._outline = _outline_samples(outline, self.config.outline_spacing_m)
        self._template_field = _template_field(
            outline, self.config.template_cell_m, margin=self.config.max_shift_m + 0.05
        )
        self._template_xy = template.vertices[:, :2]

    def register(
        self,
        frame: RgbdFrame,
        mask: np.ndarray,
        vertices: np.ndarray,
        arms: list[ArmState],
    ) -> RegistrationResult:
        """The template's pose in ``frame``, starting from the network's mesh ``vertices``.

        Args:
            frame: the RGB-D frame.
            mask: (H, W) fabric mask of the frame.
            vertices: (N, 3) the network's mesh in Σw.
            arms: the end-effector states (outline samples under their pads are left out).
        """
        config = self.config
        start = rigid_pose_of(vertices[:, :2], self._template_xy)
        height = float(np.median(vertices[:, 2]))
        homography = _plane_homography(frame, height)
        silhouette, boundary, raised = self._silhouette(frame, mask, homography, height, vertices)
        occluders = _Occluders(frame, mask, homography, start.apply(self._outline), config)
        pose = start
        for _ in range(2):  # what hides the outline depends on where it is: look again once
            visible = self._visible_outline(frame, homography, occluders, pose, arms)
            pose = self._solve(pose, silhouette, boundary, visible)
        outline_distance, _ = silhouette.sample(pose.apply(self._outline[visible]))
        inside_distance, _ = self._template_field.sample(pose.inverse_apply(boundary))
        coverage = float(np.mean(outline_distance <= config.tolerance_m)) if visible.any() else 0.0
        containment = (
            float(np.mean(inside_distance <= config.tolerance_m)) if len(boundary) else 0.0
        )
        reason = self._refusal(start, pose, coverage, containment, raised)
        return RegistrationResult(pose, start, coverage, containment, raised, not reason, reason)

    def flat_vertices(
        self, pose: PlanarPose, raised: np.ndarray | None = None, raised_height_m: float = 0.005
    ) -> np.ndarray:
        """(N, 3) the flat template at ``pose`` in Σw.

        Args:
            pose: the template's pose.
            raised: (N, 3) a mesh whose vertices above ``raised_height_m`` keep their height
                (the network's, so that the estimate's flatness stays the network's: what the
                pads or arms hide cannot be seen flat); None: all flat.
            raised_height_m: see ``raised``, m.
        """
        placed = self.template.vertices.copy()
        placed[:, :2] = pose.apply(self._template_xy)
        if raised is not None:
            up = raised[:, 2] > raised_height_m
            placed[up, 2] = raised[up, 2]
        return placed

    def _silhouette(
        self,
        frame: RgbdFrame,
        mask: np.ndarray,
        homography: np.ndarray,
        height: float,
        vertices: np.ndarray,
    ) -> tuple[_Field, np.ndarray, float]:
        """The fabric lying on the plane ``z = height`` (``homography``), on a grid around the mesh.

        Returns:
            The field of its silhouette, the silhouette's boundary points (Σw) and the fraction
            of the fabric's pixels that stand above the table instead.
        """
        config = self.config
        cell = config.cell_m
        margin = config.max_shift_m + config.truncation_m
        low = vertices[:, :2].min(axis=0) - margin
        size = np.ceil((vertices[:, :2].max(axis=0) + margin - low) / cell).astype(int) + 1
        grid_to_pixels = homography @ np.array(
            [[cell, 0.0, low[0]], [0.0, cell, low[1]], [0.0, 0.0, 1.0]]
        )
        lying, raised_fraction = _lying_fabric(frame, mask, height, config.raised_height_m)
        warped = cv2.warpPerspective(
            lying.astype(np.float32),
            grid_to_pixels,
            (int(size[0]), int(size[1])),
            flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=0.0,
        )
        inside = (warped > 0.5).astype(np.uint8)
        edge = cv2.findNonZero(inside - cv2.erode(inside, np.ones((3, 3), np.uint8)))
        boundary = np.zeros((0, 2)) if edge is None else low + edge.reshape(-1, 2) * cell
        return _Field.of_mask(inside, low, cell, exact=False), boundary, float(raised_fraction)

    def _visible_outline(
        self,
        frame: RgbdFrame,
        homography: np.ndarray,
        occluders: _Occluders,
        pose: PlanarPose,
        arms: list[ArmState],
    ) -> np.ndarray:
        """Which outline samples at ``pose`` the camera could see if the panel lay there.

        A sample is left out outside the image, within reach of a pad, or where something that is
        not fabric stands in front of the table near its pixel (an arm; no depth return counts).
        """
        world = pose.apply(self._outline)
        pixels = np.column_stack([world, np.ones(len(world))]) @ homography.T
        depth = pixels[:, 2]  # the plane's depth along the optical axis at each sample
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.round(pixels[:, 0] / depth)
            v = np.round(pixels[:, 1] / depth)
        intrinsics = frame.intrinsics
        visible = (depth > 0) & (u >= 0) & (v >= 0)
        visible &= (u < intrinsics.width) & (v < intrinsics.height)
        visible[visible] = ~occluders.hide(u[visible], v[visible], depth[visible])
        reach = self.pad_radius_m + self.config.pad_margin_m
        for arm in arms:
            visible &= np.linalg.norm(world - arm.position[:2], axis=1) > reach
        return visible

    def _solve(
        self, start: PlanarPose, silhouette: _Field, boundary: np.ndarray, visible: np.ndarray
    ) -> PlanarPose:
        """Gauss–Newton on the two one-sided terms from ``start``."""
        config = self.config
        outline = self._outline[visible]
        x, y, yaw = start.x, start.y, start.yaw
        for _ in range(config.iterations):
            pose = PlanarPose(x, y, yaw)
            # outline samples outside the silhouette (within the truncation)
            world = pose.apply(outline)
            distance, gradient = silhouette.sample(world)
            active = (distance > 0.0) & (distance < config.truncation_m)
            lever = world[active] - (x, y)
            g = gradient[active]
            rows_a = np.column_stack([g, g[:, 1] * lever[:, 0] - g[:, 0] * lever[:, 1]])
            residual_a = distance[active]
            # silhouette boundary points outside the template
            local = pose.inverse_apply(boundary)
            distance, gradient = self._template_field.sample(local)
            active = (distance > 0.0) & (distance < self._template_field.outside)
            q, g = local[active], gradient[active]
            turned = g @ pose.rotation().T
            rows_b = np.column_stack([-turned, g[:, 0] * q[:, 1] - g[:, 1] * q[:, 0]])
            residual_b = distance[active]
            weight_a = 1.0 / max(len(outline), 1)
            weight_b = 1.0 / max(len(boundary), 1)
            normal = weight_a * rows_a.T @ rows_a + weight_b * rows_b.T @ rows_b
            right = weight_a * rows_a.T @ residual_a + weight_b * rows_b.T @ residual_b
            if not np.any(right):
                break
            normal += 1e-9 * np.eye(3)  # a panel seen along one edge only leaves a direction free
            step = np.linalg.solve(normal, -right)
            x, y, yaw = x + step[0], y + step[1], yaw + step[2]
            if np.hypot(step[0], step[1]) < 1e-5 and abs(step[2]) < 1e-5:
                break
        return PlanarPose(float(x), float(y), float(yaw))

    def _refusal(
        self,
        start: PlanarPose,
        pose: PlanarPose,
        coverage: float,
        containment: float,
        raised: float,
    ) -> str:
        config = self.config
        if raised > config.max_raised:
            return f"{raised:.1%} of the fabric raised > {config.max_raised:.1%}"
        if coverage < config.min_coverage:
            return f"outline covered {coverage:.0%} < {config.min_coverage:.0%}"
        if containment < config.min_containment:
            return f"silhouette contained {containment:.0%} < {config.min_containment:.0%}"
        if np.hypot(pose.x - start.x, pose.y - start.y) > config.max_shift_m:
            return "moved farther than max_shift_m"
        turn = np.degrees(abs(np.angle(np.exp(1j * (pose.yaw - start.yaw)))))
        if turn > config.max_turn_deg:
            return "turned more than max_turn_deg"
        return ""
