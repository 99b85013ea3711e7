import numpy as np
import pytest

from control.policies.base import CoarseObservation
from control.policies.mact.features import (
    ACTION,
    DEPTH,
    MESH,
    SEGMENTED_DEPTH,
    STATE,
    TARGET_ERROR,
    DepthEncoding,
    dataset_features,
)
from control.policies.mact.observation import action_array, command_from_action, observation_arrays
from hardware.interfaces import (
    ArmCommand,
    ArmState,
    CameraIntrinsics,
    DualArmCommand,
    DualArmState,
    RgbdFrame,
)
from perception.estimator import FabricEstimate

HEIGHT, WIDTH = 10, 15


class LeftHalf:
    """A segmenter that calls the left half of the image fabric."""

    def segment(self, frame, arms=()):
        mask = np.zeros(frame.depth.shape, dtype=bool)
        mask[:, : frame.depth.shape[1] // 2] = True
        return mask


def observation(depth=None, vertices=5):
    target = np.zeros((vertices, 3))
    target[:, 0] = np.arange(vertices) * 0.01
    mesh = target + [0.02, -0.01, 0.003]
    frame = None
    if depth is not None:
        intrinsics = CameraIntrinsics(WIDTH, HEIGHT, 10.0, 10.0, WIDTH / 2, HEIGHT / 2)
        frame = RgbdFrame(
            np.zeros((HEIGHT, WIDTH, 3), np.uint8), depth.astype(np.float32), intrinsics, np.eye(4)
        )
    arms = DualArmState(
        ArmState(np.array([0.1, 0.2, 0.3]), force=np.array([0.0, 0.0, 2.5])),
        ArmState(np.array([-0.1, 0.2, 0.05]), orientation=np.array([0.0, 0.0, 0.4])),
    )
    return CoarseObservation(
        target, FabricEstimate.from_vertices(mesh, target, 1.0), frame, arms, 1.0
    )


def test_depth_is_averaged_over_the_valid_pixels_of_each_block():
    depth = np.full((HEIGHT, WIDTH), 1.0)
    depth[:5, :5] = [[2.0] * 5, [0.0] * 5, [0.0] * 5, [0.0] * 5, [0.0] * 5]  # 5 valid of 25
    depth[5:, 10:] = 0.0  # no valid pixel: stored as 0
    depth[:5, 5:10] = np.linspace(0.5, 1.5, 25).reshape(5, 5)
    stored = DepthEncoding(factor=5).encode(depth)
    assert stored.shape == (1, 2, 3) and stored.dtype == np.float32
    assert stored[0, 0, 0] == 2.0
    assert stored[0, 1, 2] == 0.0
    assert stored[0, 0, 1] == pytest.approx(1.0)
    assert stored[0, 1, 0] == 1.0


def test_the_depth_shape_needs_a_factor_that_divides_the_camera():
    assert DepthEncoding().shape(480, 640) == (1, 96, 128)
    with pytest.raises(ValueError, match="must divide the camera's 640 x 481 pixels"):
        DepthEncoding().shape(481, 640)
    with pytest.raises(ValueError, match="must divide"):
        DepthEncoding(4).encode(np.ones((HEIGHT, WIDTH)))
    for bad in (0, 2.5):
        with pytest.raises(ValueError, match="depth factor must be an integer >= 1"):
            DepthEncoding(bad)


def test_the_features_name_every_key_with_its_shape():
    features = dataset_features(562, (1, 96, 128))
    assert {k: tuple(v["shape"]) for k, v in features.items()} == {
        DEPTH: (1, 96, 128),
        SEGMENTED_DEPTH: (1, 96, 128),
        STATE: (24,),
        MESH: (562, 3),
        TARGET_ERROR: (562, 6),
        ACTION: (8,),
    }
    assert all(v["dtype"] == "float32" for v in features.values())
    assert len(features[STATE]["names"]) == 24 and len(features[ACTION]["names"]) == 8


def test_an_observation_becomes_the_frame_arrays():
    depth = np.tile(np.linspace(0.9, 1.1, WIDTH), (HEIGHT, 1))
    obs = observation(depth)
    arrays = observation_arrays(obs, DepthEncoding(5), (HEIGHT, WIDTH), LeftHalf())
    assert set(arrays) == {DEPTH, SEGMENTED_DEPTH, STATE, MESH, TARGET_ERROR}
    assert all(a.dtype == np.float32 for a in arrays.values())
    np.testing.assert_allclose(arrays[DEPTH], DepthEncoding(5).encode(depth))
    segmented = arrays[SEGMENTED_DEPTH][0]
    assert np.all(segmented[:, 2] == 0.0)  # right of the mask: no fabric
    assert np.all(segmented[:, 0] == arrays[DEPTH][0][:, 0])  # inside it: the depth
    np.testing.assert_allclose(arrays[STATE], obs.arms.as_vector())
    np.testing.assert_allclose(arrays[MESH], obs.estimate.vertices, atol=1e-7)
    np.testing.assert_allclose(arrays[TARGET_ERROR][:, :3], obs.target)
    np.testing.assert_allclose(arrays[TARGET_ERROR][:, 3:], obs.estimate.errors, atol=1e-7)


def test_before_the_first_frame_the_depth_is_zeros_and_without_a_segmenter_dseg_is_left_out():
    arrays = observation_arrays(observation(None), DepthEncoding(5), (HEIGHT, WIDTH), LeftHalf())
    assert not arrays[DEPTH].any() and not arrays[SEGMENTED_DEPTH].any()
    assert arrays[DEPTH].shape == (1, 2, 3)
    depth = np.ones((HEIGHT, WIDTH))
    assert SEGMENTED_DEPTH not in observation_arrays(
        observation(depth), DepthEncoding(5), (HEIGHT, WIDTH)
    )


def test_actions_map_both_ways_and_a_negative_force_lifts():
    command = DualArmCommand(ArmCommand(0.01, -0.02, 0.1, 4.0), ArmCommand(-0.03, 0.0, 0.0, 0.0))
    action = action_array(command)
    assert action.dtype == np.float32 and action.shape == (8,)
    np.testing.assert_allclose(command_from_action(action).as_vector(), action, atol=1e-7)
    lifted = command_from_action(np.array([0, 0, 0, -1.0, 0, 0, 0, 2.0]))
    assert lifted.left.fz == 0.0 and lifted.right.fz == 2.0
    with pytest.raises(ValueError, match="not finite"):
        command_from_action(np.full(8, np.nan))
