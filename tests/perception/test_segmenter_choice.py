"""Tests of the learned estimator's segmenter choice, SAM2 faked at the ``sam2`` SDK boundary."""

import importlib
import sys
import textwrap
from dataclasses import replace

import pytest
from perception_fixtures import Pad, render

from app.cli import main
from app.config_files import ConfigError, load_config
from hardware.interfaces import ArmState, DualArmState
from perception.estimator import EstimatorContext
from perception.learned_estimator_config import LearnedEstimatorConfig
from perception.segmentation import GeometricSegmenter, GeometricSegmenterConfig, Sam2Segmenter
from perception.segmenter_config import GeometricSegmenterChoice, Sam2SegmenterChoice

PAD = Pad(0.12, 0.05)
ARMS = DualArmState(ArmState([PAD.x, PAD.y, PAD.top]), ArmState([5.0, 0.0, 0.3]))
PAD_RADIUS_M = 0.03
ROUND_PADS = GeometricSegmenterConfig().with_round_pads(PAD_RADIUS_M)

FAKE_SAM2 = {
    "__init__.py": "CALLS = []  # (name, arguments) of every call into the fake SDK\n",
    "build_sam.py": """
        import sam2


        def build_sam2(model_config, checkpoint, device="cuda"):
            sam2.CALLS.append(("build_sam2", (model_config, checkpoint, device)))
            return {"model_config": model_config}
    """,
    "sam2_image_predictor.py": """
        import numpy as np

        import sam2


        class SAM2ImagePredictor:
            def __init__(self, model):
                self.model = model
                self.shape = None

            def set_image(self, image):
                sam2.CALLS.append(("set_image", image.shape))
                self.shape = image.shape[:2]

            def predict(self, point_coords, point_labels, box, multimask_output=True):
                sam2.CALLS.append(("predict", (len(point_coords), multimask_output)))
                x0, y0, x1, y1 = (int(v) for v in box)
                mask = np.zeros((1, *self.shape), dtype=np.float32)
                mask[0, y0 : y1 + 1, x0 : x1 + 1] = 1.0
                return mask, np.ones(1), np.zeros((1, 256, 256))
    """,
}


def _forget_sam2(monkeypatch):
    for name in [name for name in sys.modules if name == "sam2" or name.startswith("sam2.")]:
        monkeypatch.delitem(sys.modules, name)


@pytest.fixture
def fake_sam2(tmp_path, monkeypatch):
    """A fake ``sam2`` package on ``sys.path``; returns its module (``CALLS`` records the calls)."""
    package = tmp_path / "site" / "sam2"
    package.mkdir(parents=True)
    for name, text in FAKE_SAM2.items():
        (package / name).write_text(textwrap.dedent(text))
    _forget_sam2(monkeypatch)
    monkeypatch.syspath_prepend(str(tmp_path / "site"))
    for name in ("sam2", "sam2.build_sam", "sam2.sam2_image_predictor"):
        module = importlib.import_module(name)
        del sys.modules[name]
        monkeypatch.setitem(sys.modules, name, module)  # so that teardown removes it
    return sys.modules["sam2"]


@pytest.fixture
def no_sam2(monkeypatch):
    """``sam2`` cannot be imported, whether or not it is installed."""
    _forget_sam2(monkeypatch)
    monkeypatch.setitem(sys.modules, "sam2", None)


@pytest.fixture
def checkpoint(tmp_path):
    path = tmp_path / "sam2.1_hiera_tiny.pt"
    path.write_bytes(b"read by the real build_sam2 only")
    return path


def _sam2_overrides(checkpoint):
    return [("estimator.segmenter.type", "sam2"), ("estimator.segmenter.checkpoint", checkpoint)]


def test_the_default_segmenter_is_the_geometric_one_with_the_cell_s_round_pads(template):
    config = load_config()
    assert config.estimator.segmenter == GeometricSegmenterChoice()
    assert LearnedEstimatorConfig().segmenter == GeometricSegmenterChoice()
    estimator = config.estimator.build(EstimatorContext(template, PAD_RADIUS_M))
    assert type(estimator.segmenter) is GeometricSegmenter
    assert estimator.segmenter.config == ROUND_PADS


def test_sam2_chosen_by_overrides_segments_the_estimator_s_frames(fake_sam2, checkpoint, template):
    overrides = [*_sam2_overrides(checkpoint), ("estimator.segmenter.positive_points", 2)]
    config = load_config(overrides=overrides)
    assert config.estimator.segmenter == Sam2SegmenterChoice(checkpoint, positive_points=2)
    estimator = config.estimator.build(EstimatorContext(template, PAD_RADIUS_M))
    assert isinstance(estimator.segmenter, Sam2Segmenter)
    assert estimator.segmenter.prompt.config == ROUND_PADS
    frame, _ = render(template.outline - template.outline.mean(axis=0), pads=[PAD])
    estimate = estimator.estimate(frame, ARMS, 0.0, template.vertices)
    assert estimate is not None and estimate.is_finite()
    built = ("build_sam2", ("configs/sam2.1/sam2.1_hiera_t.yaml", str(checkpoint), "cpu"))
    calls = fake_sam2.CALLS
    assert calls == [built, ("set_image", frame.rgb.shape), ("predict", (2, False))]


def test_rtff_run_with_sam2_finishes_on_the_fake(fake_sam2, checkpoint, capsys):
    sam2 = [f"--set={key}={value}" for key, value in _sam2_overrides(checkpoint)]
    fewer_frames = "--set=estimator_rate_hz=2"  # each frame costs the network's forward pass
    assert main(["run", "--timeout", "1", "--no-record", "--no-progress", fewer_frames, *sam2]) == 0
    assert "Traceback" not in capsys.readouterr().err
    assert [name for name, _ in fake_sam2.CALLS[:2]] == ["build_sam2", "set_image"]
    assert ("predict", (3, False)) in fake_sam2.CALLS


def _one_line_error(capsys, argv):
    assert main(["run", "--timeout", "1", "--no-record", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rtff: error: ") and "\n" not in err and "Traceback" not in err
    return err


def test_a_missing_checkpoint_or_sam2_package_is_one_line(no_sam2, checkpoint, tmp_path, capsys):
    chosen = "--set=estimator.segmenter.type=sam2"
    assert "estimator.segmenter.checkpoint must name" in _one_line_error(capsys, [chosen])
    absent = f"--set=estimator.segmenter.checkpoint={tmp_path / 'absent.pt'}"
    assert "never downloads" in _one_line_error(capsys, [chosen, absent])
    present = f"--set=estimator.segmenter.checkpoint={checkpoint}"
    assert "pip install sam2" in _one_line_error(capsys, [chosen, present])


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("positive_points", 0, "estimator.segmenter: positive_points must be an integer >= 1"),
        ("device", "", "estimator.segmenter: device must name"),
        ("bogus", 1, "estimator.segmenter.bogus: unknown key"),
    ],
)
def test_bad_sam2_values_are_refused_naming_the_key(checkpoint, key, value, message):
    overrides = [*_sam2_overrides(checkpoint), (f"estimator.segmenter.{key}", value)]
    with pytest.raises(ConfigError, match=message):
        load_config(overrides=overrides)


def test_an_unknown_segmenter_kind_names_the_known_ones():
    with pytest.raises(ConfigError, match="estimator.segmenter.type: unknown kind 'magic'.*sam2"):
        load_config(overrides=[("estimator.segmenter.type", "magic")])


def test_the_fake_sam2_does_not_outlive_its_test():  # runs after the tests that use it
    assert not any(
        hasattr(module, "CALLS") for name, module in sys.modules.items() if "sam2" in name
    )


def test_the_geometric_segmenter_s_colour_model_is_a_config_key(template):
    config = load_config(overrides=[("estimator.segmenter.colour_model", "table")])
    estimator = config.estimator.build(EstimatorContext(template, PAD_RADIUS_M))
    assert estimator.segmenter.config == replace(ROUND_PADS, colour_model="table")
    with pytest.raises(ConfigError, match="colour_model must be one of fabric_cluster, table"):
        load_config(overrides=[("estimator.segmenter.colour_model", "kmeans")])
