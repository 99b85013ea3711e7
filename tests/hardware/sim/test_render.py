import numpy as np
import pytest

from hardware.interfaces import CameraIntrinsics
from hardware.sim import shapes
from hardware.sim.camera import deproject, look_at
from hardware.sim.render import (
    LABEL_FABRIC,
    LABEL_NONE,
    LABEL_ROBOT,
    LABEL_TABLE,
    Renderer,
    Shading,
)
from hardware.sim.shapes import Surface, SurfaceMesh

INTRINSICS = CameraIntrinsics.from_fov(160, 120, 70.0, 55.0)
TOP_DOWN = look_at((0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 1.0, 0.0))
BIG_TABLE = shapes.table((4.0, 4.0))


def _plane_depth(camera_to_world: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """Depth along the optical axis where each pixel's ray meets the plane ``n . x = offset``."""
    v, u = np.mgrid[0 : INTRINSICS.height, 0 : INTRINSICS.width]
    origin = camera_to_world[:3, 3]
    ray = deproject(u, v, np.ones(u.shape), INTRINSICS, camera_to_world) - origin  # depth 1
    return (offset - normal @ origin) / (ray @ normal)


def _grid_sheet(size: float, n: int, height: float, seed: int) -> SurfaceMesh:
    """A jittered, randomly split triangle grid: many shared edges at odd angles."""
    rng = np.random.default_rng(seed)
    ticks = np.linspace(-size / 2, size / 2, n)
    xx, yy = np.meshgrid(ticks, ticks)
    xy = np.stack([xx.ravel(), yy.ravel()], 1)
    interior = (np.abs(xy) < size / 2 - 1e-9).all(axis=1)
    xy[interior] += rng.uniform(-0.3, 0.3, (interior.sum(), 2)) * (ticks[1] - ticks[0])
    faces = []
    for i in range(n - 1):
        for j in range(n - 1):
            a, b, c, d = i * n + j, i * n + j + 1, (i + 1) * n + j + 1, (i + 1) * n + j
            faces += [[a, b, c], [a, c, d]] if rng.random() < 0.5 else [[a, b, d], [b, c, d]]
    vertices = np.column_stack([xy, np.full(len(xy), height)])
    return shapes.fabric(vertices, np.array(faces), xy)


def test_bare_table_depth_is_the_plane_depth_top_down():
    result = Renderer(INTRINSICS, TOP_DOWN).render([BIG_TABLE])
    np.testing.assert_allclose(result.depth, 1.0, rtol=0, atol=1e-6)
    assert (result.labels == LABEL_TABLE).all()
    assert result.depth.dtype == np.float32 and result.rgb.dtype == np.uint8


def test_bare_table_depth_is_the_plane_depth_for_a_tilted_camera():
    pose = look_at((0.2, -0.5, 0.8), (0.05, 0.1, 0.0), (0.0, 1.0, 0.0))
    result = Renderer(INTRINSICS, pose).render([shapes.table((3.0, 3.0))])
    expected = _plane_depth(pose, np.array([0.0, 0.0, 1.0]), 0.0)
    v, u = np.mgrid[0 : INTRINSICS.height, 0 : INTRINSICS.width]
    hit = deproject(u, v, expected, INTRINSICS, pose)
    on_table = (np.abs(hit[..., :2]) < 1.49).all(axis=-1)
    assert on_table.mean() > 0.8 and np.ptp(expected[on_table]) > 0.3  # really tilted
    np.testing.assert_allclose(result.depth[on_table], expected[on_table], rtol=1e-6)
    assert (result.labels[on_table] == LABEL_TABLE).all()


def test_a_sloped_plane_gets_perspective_correct_depth():
    normal = np.array([0.3, -0.2, 1.0])
    normal /= np.linalg.norm(normal)
    offset = 0.1 * normal[2]  # through (0, 0, 0.1)
    corners = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
    z = (offset - corners @ normal[:2]) / normal[2]
    slope = SurfaceMesh(
        np.column_stack([corners, z]),
        np.array([[0, 1, 2], [0, 2, 3]]),
        np.tile(normal, (4, 1)),
        Surface.ROBOT,
    )
    result = Renderer(INTRINSICS, TOP_DOWN).render([slope])
    np.testing.assert_allclose(result.depth, _plane_depth(TOP_DOWN, normal, offset), rtol=1e-6)


def test_a_finite_table_leaves_no_return_outside_it():
    result = Renderer(INTRINSICS, TOP_DOWN).render([shapes.table((0.6, 0.4), center=(0.1, 0.05))])
    v, u = np.mgrid[0 : INTRINSICS.height, 0 : INTRINSICS.width]
    xy = deproject(u, v, np.ones(u.shape), INTRINSICS, TOP_DOWN)[..., :2]
    pixel = 1.0 / INTRINSICS.fx  # metres per pixel on the table
    distance_inside = np.minimum(0.3 - np.abs(xy[..., 0] - 0.1), 0.2 - np.abs(xy[..., 1] - 0.05))
    inside, outside = distance_inside > pixel, distance_inside < -pixel
    assert (result.labels[inside] == LABEL_TABLE).all()
    assert (result.labels[outside] == LABEL_NONE).all() and (result.depth[outside] == 0).all()
    assert (result.rgb[outside] == 0).all()


def test_the_nearer_surface_wins_whatever_the_drawing_order():
    block = shapes.box(np.array([0.05, -0.02, 0.05]), (0.04, 0.03, 0.05), yaw=0.4)
    renderer = Renderer(INTRINSICS, TOP_DOWN)
    first, second = renderer.render([BIG_TABLE, block]), renderer.render([block, BIG_TABLE])
    for name in ("depth", "rgb", "labels"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))
    u = round(INTRINSICS.cx + INTRINSICS.fx * 0.05)
    v = round(INTRINSICS.cy + INTRINSICS.fy * 0.02)  # image rows run towards -y
    assert first.labels[v, u] == LABEL_ROBOT
    assert first.depth[v, u] == pytest.approx(0.9, abs=1e-6)


def test_shared_edges_leave_no_cracks():
    sheet = _grid_sheet(0.4, 25, 0.01, seed=3)
    result = Renderer(INTRINSICS, TOP_DOWN).render([sheet, BIG_TABLE])
    v, u = np.mgrid[0 : INTRINSICS.height, 0 : INTRINSICS.width]
    xy = deproject(u, v, np.full(u.shape, 0.99), INTRINSICS, TOP_DOWN)[..., :2]
    inside = (np.abs(xy) < 0.2 - 2.0 / INTRINSICS.fx).all(axis=-1)
    assert inside.sum() > 1000
    assert (result.labels[inside] == LABEL_FABRIC).all()
    np.testing.assert_allclose(result.depth[inside], 0.99, atol=1e-6)


def test_rendering_is_deterministic():
    sheet = _grid_sheet(0.4, 15, 0.01, seed=1)
    renderer = Renderer(INTRINSICS, TOP_DOWN)
    first = renderer.render([sheet, BIG_TABLE])
    second = Renderer(INTRINSICS, TOP_DOWN).render([sheet, BIG_TABLE])
    np.testing.assert_array_equal(first.rgb, second.rgb)
    np.testing.assert_array_equal(first.depth, second.depth)


def test_a_flat_surface_is_shaded_by_lambert_with_ambient():
    shading = Shading(table_rgb=(200, 100, 50), light_direction=(0.0, 0.6, 0.8), ambient=0.25)
    result = Renderer(INTRINSICS, TOP_DOWN, shading).render([BIG_TABLE])
    expected = np.round(np.array([200, 100, 50]) * (0.25 + 0.75 * 0.8))
    assert (result.rgb == expected.astype(np.uint8)).all()


def test_the_weave_texture_is_fixed_to_the_template_coordinates():
    shift = 3 * 0.99 / INTRINSICS.fx  # metres that move the sheet by exactly 3 pixels in u
    sheet = _grid_sheet(0.3, 10, 0.01, seed=2)
    moved = shapes.fabric(sheet.vertices + [shift, 0.0, 0.0], sheet.faces, sheet.uv)
    renderer = Renderer(INTRINSICS, TOP_DOWN, Shading(weave_period=0.02, weave_contrast=0.5))
    before, after = renderer.render([sheet, BIG_TABLE]), renderer.render([moved, BIG_TABLE])
    fabric = before.labels == LABEL_FABRIC
    assert before.rgb[fabric].std(axis=0).max() > 5  # textured
    assert before.rgb[before.labels == LABEL_TABLE].std(axis=0).max() == 0  # plain
    interior = fabric[:, :-3] & fabric[:, 3:] & (after.labels[:, 3:] == LABEL_FABRIC)
    diff = np.abs(before.rgb[:, :-3].astype(int) - after.rgb[:, 3:].astype(int))
    assert diff[interior].max() <= 1


def test_triangles_behind_the_near_plane_are_dropped():
    through_camera = shapes.box(np.array([0.0, 0.0, 1.0]), (0.05, 0.05, 0.05))
    result = Renderer(INTRINSICS, TOP_DOWN, near=0.1).render([through_camera, BIG_TABLE])
    assert (result.labels == LABEL_TABLE).all()


def test_shapes_validate_their_arguments():
    with pytest.raises(ValueError, match="face indices"):
        SurfaceMesh(np.zeros((3, 3)), np.array([[0, 1, 3]]), np.zeros((3, 3)), Surface.ROBOT)
    with pytest.raises(ValueError, match="radius"):
        shapes.cylinder(np.zeros(3), np.ones(3), 0.0)
    with pytest.raises(ValueError, match="weave_contrast"):
        Shading(weave_contrast=1.0)
    with pytest.raises(ValueError, match="near plane"):
        Renderer(INTRINSICS, TOP_DOWN, near=0.0)


def test_cylinders_and_pads_are_closed_and_face_outwards():
    for mesh in (
        shapes.cylinder(np.array([0.1, 0.0, 0.0]), np.array([0.0, 0.2, 0.3]), 0.03),
        shapes.pad(np.array([0.0, 0.0, 0.001]), 0.3, 0.025, 0.03),
        shapes.pad(np.array([0.0, 0.0, 0.001]), 0.3, (0.06, 0.04), 0.03),
    ):
        centre = mesh.vertices.mean(axis=0)
        corners = mesh.vertices[mesh.faces]
        face_normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])
        outward = np.einsum("ij,ij->i", face_normals, corners.mean(axis=1) - centre)
        assert (outward > 0).all()
        np.testing.assert_allclose(np.linalg.norm(mesh.normals, axis=1), 1.0)
        # a closed surface's face normals (area-weighted) sum to zero
        np.testing.assert_allclose(face_normals.sum(axis=0), 0.0, atol=1e-12)


def _assert_same_render(first, second):
    for name in ("depth", "rgb", "labels"):
        np.testing.assert_array_equal(getattr(first, name), getattr(second, name))


def test_static_meshes_render_as_if_drawn_after_the_moving_ones():
    # a sheet above the table, and a block standing through it: the block pokes out of the table
    # (static nearer there) and the sheet covers part of it (moving nearer there)
    sheet = _grid_sheet(0.3, 12, 0.02, seed=5)
    block = shapes.box(np.array([0.1, 0.05, 0.0]), (0.05, 0.04, 0.05))
    renderer = Renderer(INTRINSICS, TOP_DOWN)
    layered = renderer.render([sheet], static=[block, BIG_TABLE])
    _assert_same_render(layered, Renderer(INTRINSICS, TOP_DOWN).render([sheet, block, BIG_TABLE]))
    assert {LABEL_FABRIC, LABEL_ROBOT, LABEL_TABLE} <= set(np.unique(layered.labels).tolist())
    moved = _grid_sheet(0.3, 12, 0.02, seed=6)  # the cached static layer serves the next frame
    _assert_same_render(
        renderer.render([moved], static=[block, BIG_TABLE]),
        Renderer(INTRINSICS, TOP_DOWN).render([moved, block, BIG_TABLE]),
    )


def test_other_static_meshes_are_rendered_anew():
    renderer = Renderer(INTRINSICS, TOP_DOWN)
    renderer.render([], static=[BIG_TABLE])
    small = shapes.table((0.2, 0.2))
    _assert_same_render(
        renderer.render([], static=[small]), Renderer(INTRINSICS, TOP_DOWN).render([small])
    )
