"""Tests of the ``rtff train-gat`` and ``rtff eval-perception`` commands' flags."""

import argparse

from app.cli import build_parser
from app.commands import eval_perception, train_gat
from perception.gat import MeshGATConfig
from perception.gat.evaluation import OCCLUSION_LEVELS, EvalConfig
from perception.gat.training import TrainConfig


def test_command_line_defaults_are_the_config_defaults():
    parser = argparse.ArgumentParser()
    train_gat.add_arguments(parser)
    args = parser.parse_args(["--data", "d", "--out", "o"])
    config, model = TrainConfig(data="d", out="o"), MeshGATConfig()
    assert (args.epochs, args.batch_size, args.lr, args.lr_schedule) == (
        config.epochs,
        config.batch_size,
        config.learning_rate,
        config.lr_schedule,
    )
    assert (args.lambda_key, args.lambda_cham, args.seed, args.threads) == (
        config.weights.keypoint,
        config.weights.chamfer,
        config.seed,
        config.threads,
    )
    assert (args.encoder_width, args.hidden, args.heads, args.layers, args.iterations) == (
        model.encoder_width,
        model.hidden,
        model.heads,
        model.layers,
        model.iterations,
    )
    evaluation = argparse.ArgumentParser()
    eval_perception.add_arguments(evaluation)
    eval_args = evaluation.parse_args(["--data", "d", "--checkpoint", "c"])
    eval_config = EvalConfig(data="d", checkpoint="c", out="o")
    assert tuple(eval_args.levels) == eval_config.levels
    assert eval_perception.OCCLUSION_LEVELS == OCCLUSION_LEVELS
    assert eval_args.refine_steps == eval_config.refine.steps
    assert (eval_args.seed, eval_args.threads) == (eval_config.seed, eval_config.threads)


def test_the_rtff_parser_has_both_commands():
    parser = build_parser()
    train_args = parser.parse_args(["train-gat", "--data", "d", "--out", "o", "--resume"])
    assert train_args.handler is train_gat.run and train_args.resume
    eval_args = parser.parse_args(["eval-perception", "--data", "d", "--checkpoint", "c"])
    assert eval_args.handler is eval_perception.run
