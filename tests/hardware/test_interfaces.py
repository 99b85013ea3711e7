import numpy as np
import pytest

from hardware.interfaces import (
    Arm,
    ArmCommand,
    ArmState,
    CameraIntrinsics,
    ConnectionContext,
    DualArm,
    DualArmCommand,
    DualArmState,
    PairedDualArm,
    PanelGeometry,
    RgbdFrame,
)
from perception.template import TemplateMesh


def test_arm_state_vector_round_trip():
    state = ArmState(
        [0.1, 0.2, 0.03], [0.0, 0.0, 0.5], [0.4, -0.1, 3.0], [0.0, 0.0, 0.01], timestamp=1.5
    )
    vector = state.as_vector()
    assert vector.shape == (12,)
    again = ArmState.from_vector(vector, timestamp=1.5)
    np.testing.assert_array_equal(again.as_vector(), vector)
    assert state.fz == 3.0 and state.yaw == 0.5
    dual = DualArmState(state, ArmState.from_vector(-vector))
    assert dual.as_vector().shape == (24,)
    np.testing.assert_array_equal(
        DualArmState.from_vector(dual.as_vector()).right.as_vector(), -vector
    )
    assert dual.side("right") is dual.right
    with pytest.raises(ValueError, match="arm side"):
        dual.side("middle")


def test_arm_state_rejects_bad_vectors():
    with pytest.raises(ValueError, match="position must have 3 elements"):
        ArmState([0.0, 0.0])
    with pytest.raises(ValueError, match="force must be finite"):
        ArmState([0, 0, 0], force=[0, 0, np.nan])


def test_arm_command_vector_round_trip_and_validation():
    command = ArmCommand(0.01, -0.02, 0.1, 4.0)
    np.testing.assert_array_equal(command.as_vector(), [0.01, -0.02, 0.1, 4.0])
    assert command.presses and not ArmCommand().presses
    dual = DualArmCommand(command, ArmCommand())
    assert DualArmCommand.from_vector(dual.as_vector()) == dual
    with pytest.raises(ValueError, match="fz must be >= 0"):
        ArmCommand(fz=-1.0)
    with pytest.raises(ValueError, match="finite"):
        ArmCommand(vx=np.inf)
    with pytest.raises(ValueError, match="8 elements"):
        DualArmCommand.from_vector(np.zeros(7))


def test_arm_command_profile_is_checked_and_not_part_of_the_action():
    profile = np.zeros((25, 3))
    command = ArmCommand(0.01, 0.0, 0.0, 3.0, profile=profile)
    assert command.as_vector().shape == (4,)
    assert command == ArmCommand(0.01, 0.0, 0.0, 3.0)
    with pytest.raises(ValueError, match=r"profile must be finite \(K, 3\)"):
        ArmCommand(profile=np.zeros((25, 4)))


def test_camera_intrinsics_from_field_of_view():
    intrinsics = CameraIntrinsics.from_fov(640, 480, 70.0, 55.0)
    assert intrinsics.fx == pytest.approx(320 / np.tan(np.radians(35)))
    assert intrinsics.cx == pytest.approx(319.5)
    assert intrinsics.matrix.shape == (3, 3)
    with pytest.raises(ValueError, match="field of view"):
        CameraIntrinsics.from_fov(640, 480, 190.0, 55.0)
    with pytest.raises(ValueError, match="image size"):
        CameraIntrinsics(0, 480, 1.0, 1.0, 0.0, 0.0)


def test_rgbd_frame_checks_shapes_and_types():
    intrinsics = CameraIntrinsics.from_fov(4, 3, 60.0, 45.0)
    rgb = np.zeros((3, 4, 3), np.uint8)
    depth = np.ones((3, 4), np.float32)
    RgbdFrame(rgb, depth, intrinsics, np.eye(4))
    with pytest.raises(ValueError, match="depth must be float32"):
        RgbdFrame(rgb, depth.astype(np.float64), intrinsics, np.eye(4))
    with pytest.raises(ValueError, match="rgb must be uint8"):
        RgbdFrame(rgb[:2], depth, intrinsics, np.eye(4))


class _RecordingArm(ConnectionContext):
    def __init__(self, position):
        self.connected = False
        self.sent = []
        self.position = position

    def connect(self):
        self.connected = True

    def is_connected(self):
        return self.connected

    def disconnect(self):
        self.connected = False

    def read(self):
        return ArmState(self.position)

    def send(self, command):
        self.sent.append(command)


def test_paired_dual_arm_fans_out_to_both_arms():
    left, right = _RecordingArm([0, 0, 0]), _RecordingArm([1, 0, 0])
    assert isinstance(left, Arm)
    pair = PairedDualArm(left, right)
    assert isinstance(pair, DualArm)
    with pair as dual:
        assert dual.is_connected()
        dual.send(DualArmCommand(ArmCommand(vx=0.1), ArmCommand(vy=0.2)))
        assert dual.read().right.position[0] == 1.0
    assert not left.is_connected() and not right.is_connected()
    assert left.sent[0].vx == 0.1 and right.sent[0].vy == 0.2


def test_a_template_mesh_is_a_panel_geometry(rectangle):
    geometry: PanelGeometry = rectangle
    assert isinstance(geometry, TemplateMesh) and isinstance(geometry, PanelGeometry)
    missing = {name: getattr(rectangle, name) for name in ("vertices", "edges", "is_boundary")}
    assert not isinstance(type("NoFaces", (), missing)(), PanelGeometry)
