import dataclasses
import json
import shutil

import numpy as np
import pytest
from matplotlib.image import imread

from app.cli import main
from app.synthetic_data import GenerateDataConfig, generate_data
from perception.dataset_sheet import write_contact_sheet
from perception.template import default_template


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("data")
    config = dataclasses.replace(GenerateDataConfig.test_size(count=4), shard_size=4)
    generate_data(out, config, default_template(n_vertices=60), progress=False)
    return out


def test_show_data_writes_one_row_per_sample(dataset, tmp_path, capsys):
    one, three = tmp_path / "one.png", tmp_path / "three.png"
    assert main(["show-data", str(dataset), "--png", str(one), "--count", "1"]) == 0
    assert main(["show-data", str(dataset), "--png", str(three), "--count", "3"]) == 0
    assert str(three) in capsys.readouterr().out
    assert one.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    small, large = imread(one), imread(three)
    assert small.shape[1] == large.shape[1] and large.shape[0] == pytest.approx(
        3 * small.shape[0], rel=0.1
    )


def test_augmented_sheet_differs_and_sheets_are_reproducible(dataset, tmp_path):
    plain = write_contact_sheet(dataset, tmp_path / "plain.png", count=2)
    again = write_contact_sheet(dataset, tmp_path / "again.png", count=2)
    augmented = write_contact_sheet(dataset, tmp_path / "augmented.png", count=2, augment=True)
    assert np.array_equal(imread(plain), imread(again))
    assert not np.array_equal(imread(plain), imread(augmented))


def test_a_dataset_without_its_template_file_still_draws(dataset, tmp_path):
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy)
    (copy / "template.npz").unlink()
    assert write_contact_sheet(copy, tmp_path / "sheet.png", count=1).is_file()


def test_an_incomplete_dataset_is_a_clear_error(dataset, tmp_path, capsys):
    copy = tmp_path / "copy"
    shutil.copytree(dataset, copy)
    manifest = json.loads((copy / "manifest.json").read_text())
    (copy / "manifest.json").write_text(json.dumps(dict(manifest, complete=False)))
    assert main(["show-data", str(copy), "--png", str(tmp_path / "x.png")]) == 2
    assert "incomplete" in capsys.readouterr().err
    with pytest.raises(ValueError, match="count must be >= 1"):
        write_contact_sheet(dataset, tmp_path / "y.png", count=0)
