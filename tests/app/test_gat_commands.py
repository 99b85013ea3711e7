"""Tests of the ``rtff train-gat``, ``rtff eval-perception`` and ``rtff generate-data`` configs."""

import argparse
from pathlib import Path

import pytest

from app.cli import build_parser, main
from app.commands import eval_perception, generate_data, train_gat
from app.config_files import ConfigError, dump
from app.synthetic_data import GenerateDataConfig
from perception.gat import MeshGATConfig
from perception.gat.evaluation import OCCLUSION_LEVELS, EvalConfig
from perception.gat.losses import LossWeights
from perception.gat.training import TrainConfig


def parse(module, argv):
    parser = argparse.ArgumentParser()
    module.add_arguments(parser)
    return parser.parse_args(argv)


def test_without_flags_the_configs_are_the_defaults():
    assert train_gat.config_of(parse(train_gat, ["--data", "d", "--out", "o"])) == TrainConfig(
        data=Path("d"), out=Path("o")
    )
    args = parse(eval_perception, ["--data", "d", "--checkpoint", "c"])
    assert eval_perception.config_of(args) == EvalConfig(data=Path("d"), checkpoint=Path("c"))
    assert eval_perception.OCCLUSION_LEVELS == OCCLUSION_LEVELS
    args = parse(generate_data, ["--out", "o"])
    assert generate_data.config_from_arguments(args) == GenerateDataConfig()


def test_flags_set_their_keys():
    argv = ["--data", "d", "--out", "o", "--epochs", "7", "--lr", "3e-4", "--lambda-cham", "0.2"]
    config = train_gat.config_of(parse(train_gat, [*argv, "--heads", "2", "--no-progress"]))
    assert (config.epochs, config.learning_rate, config.model.heads) == (7, 3e-4, 2)
    assert config.weights == LossWeights(1.0, 0.2, 1.0) and not config.progress
    assert config.model == MeshGATConfig(heads=2)
    args = parse(eval_perception, ["--data", "d", "--checkpoint", "c", "--refine-steps", "0"])
    assert eval_perception.config_of(args).refine.steps == 0
    assert train_gat.config_of(parse(train_gat, [*argv, "--init", "c"])).init == Path("c")
    args = parse(eval_perception, ["--data", "d", "--checkpoint", "c", "--split", "all"])
    assert eval_perception.config_of(args).split == "all"


def test_a_config_file_sets_keys_that_flags_and_set_override(tmp_path):
    path = tmp_path / "train.yaml"
    path.write_text("data: runs/data\nout: runs/model\nepochs: 12\nmodel:\n  heads: 8\n")
    args = parse(train_gat, ["--config", str(path), "--epochs", "20", "--set", "model.layers=2"])
    config = train_gat.config_of(args)
    assert config.data == Path("runs/data") and config.epochs == 20
    assert (config.model.heads, config.model.layers) == (8, 2)
    (tmp_path / "resolved.yaml").write_text(dump(config))
    again = train_gat.config_of(parse(train_gat, ["--config", str(tmp_path / "resolved.yaml")]))
    assert again == config


def test_generate_data_takes_a_config_on_top_of_the_test_size(tmp_path):
    path = tmp_path / "data.yaml"
    path.write_text("count: 30\npad_pressing: 0.25\n")
    args = parse(generate_data, ["--out", "o", "--test-size", "--config", str(path)])
    config = generate_data.config_from_arguments(args)
    base = GenerateDataConfig.test_size()
    assert (config.count, config.pad_pressing, config.raster) == (30, 0.25, base.raster)
    args = parse(generate_data, ["--out", "o", "--set", "pad_pressing=2"])
    with pytest.raises(ConfigError, match="pad_pressing must be a probability"):
        generate_data.config_from_arguments(args)


def test_missing_required_keys_and_unknown_keys_are_one_line_errors(capsys):
    assert main(["train-gat", "--out", "o"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rtff: error:") and "data" in err and "\n" not in err
    assert main(["eval-perception", "--data", "d", "--checkpoint", "c", "--set", "bogus=1"]) == 2
    assert "bogus: unknown key" in capsys.readouterr().err


def test_the_rtff_parser_has_both_commands():
    parser = build_parser()
    train_args = parser.parse_args(["train-gat", "--data", "d", "--out", "o", "--resume"])
    assert train_args.handler is train_gat.run and train_args.resume
    eval_args = parser.parse_args(["eval-perception", "--data", "d", "--checkpoint", "c"])
    assert eval_args.handler is eval_perception.run


def test_train_gat_for_a_template_makes_its_data_and_starts_from_the_any_panel_model(
    tmp_path, capsys
):
    from app.config import SHIPPED_ANY_PANEL_CHECKPOINT
    from perception.gat import read_checkpoint_metadata, serves_any_panel

    outline = tmp_path / "pocket.json"
    outline.write_text('{"units": "mm", "outline": [[0,0],[200,-60],[400,0],[400,300],[0,300]]}')
    data, out = tmp_path / "data", tmp_path / "run"
    argv = ["train-gat", "--template", str(outline), "--data", str(data), "--out", str(out)]
    short = ["--samples", "10", "--epochs", "1", "--batch-size", "4", "--no-progress"]
    assert main([*argv, *short]) == 0
    assert "generating 10 samples of pocket" in capsys.readouterr().out
    metadata = read_checkpoint_metadata(out / "best.safetensors")
    assert metadata["template"]["name"] == "pocket" and not serves_any_panel(metadata)
    card = (out / "model_card.md").read_text()
    assert f"initial weights: `{SHIPPED_ANY_PANEL_CHECKPOINT}`" in card

    other = tmp_path / "other.json"
    other.write_text('{"units": "mm", "outline": [[0,0],[300,0],[300,300],[0,300]]}')
    again = ["train-gat", "--template", str(other), "--data", str(data), "--out", str(out)]
    assert main([*again, *short]) == 2
    assert "was made for template 'pocket'" in capsys.readouterr().err
