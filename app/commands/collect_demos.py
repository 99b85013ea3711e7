"""``rtff collect-demos``: demonstrations of the coarse phase as a LeRobot dataset.

The recorder is :mod:`app.demonstrations` (imported when the command runs, so that the ``rtff``
command starts fast). ``--config`` is a run config file, as for ``rtff run``: it becomes the
``run`` section of the collection's config tree (:class:`app.demonstrations.
DemoCollectionConfig`), whose keys ``--set`` changes (``--set run.cell.fabric=cotton_light``,
``--set perturbations.rewrinkle.probability=0``).

``--teleop keyboard|spacemouse`` records an operator's demonstrations instead of the expert's,
in the same dataset format, on the wall clock (see :mod:`app.demonstrations` and
:mod:`app.teleop`; the controls: ``rtff teleop --help``); ``--keys FILE`` replays a key script
instead of the terminal.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from app.commands._arguments import (
    add_no_progress,
    add_timeout,
    add_workers,
    check_output_folder,
    count,
    index,
)

NAME = "collect-demos"
ORDER = 75
HELP = "record coarse-phase demonstrations (scripted expert or teleoperated) as a LeRobot dataset"
DESCRIPTION = (
    "The scripted expert demonstrates the coarse phase in simulation at 20 Hz (random start, "
    "neckline and target, re-wrinkled regions and displaced grasps), seen through the learned "
    "estimator; each frame stores depth, segmented depth, the arm states, the estimated mesh, "
    "the target with its errors and the 8-D action. Deterministic per episode, resumable, "
    "stored locally as a LeRobot dataset. With --teleop an operator demonstrates on the wall "
    "clock, with the same frames and the re-wrinkles (scheduled, or on the operator's key)."
)
EXAMPLES = """\
rtff collect-demos --episodes 50 --out data/demos
rtff collect-demos --episodes 50 --out data/demos --workers 2      # the same dataset, faster
rtff collect-demos --episodes 500 --out /shared/demos --executor ray --ray-address auto
rtff collect-demos --episodes 10 --out data/demos_oracle --estimator oracle
rtff collect-demos --episodes 20 --out data/demos_mixed --materials cotton_light cotton_heavy
rtff collect-demos --episodes 5 --out data/demos_calm --set perturbations.grasp_probability=0 \\
    --set perturbations.rewrinkle.probability=0
rtff collect-demos --teleop keyboard --episodes 5 --out data/demos_teleop --timeout 180
rtff collect-demos --teleop spacemouse --episodes 20 --out data/demos_spacemouse
"""

SHORTCUTS = {
    "episodes": "episodes",
    "seed": "seed",
    "workers": "workers",
    "timeout": "timeout_s",
    "estimator": "run.estimator.type",
    "checkpoint": "run.estimator.checkpoint",
    "materials": "materials",
    "repo_id": "repo_id",
    "teleop": "teleop.device.type",
    "keys": "teleop.device.script",
}
"""Flag -> key of :class:`app.demonstrations.DemoCollectionConfig` it stands for."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The options of ``rtff collect-demos``."""
    from app.config_files import add_config_arguments
    from app.executors import add_executor_arguments

    add_config_arguments(
        parser,
        config_help="run config YAML file, the run section (default: the packaged "
        "app/configs/default.yaml)",
        set_help="override one key of the collection's config, e.g. --set "
        "run.cell.fabric=cotton_light or --set perturbations.rewrinkle.probability=0 "
        "(repeatable; after the flags)",
    )
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="dataset folder")
    parser.add_argument("--episodes", type=count, help="episodes: episodes (default: 50)")
    parser.add_argument("--seed", type=index, help="seed: collection seed (default: 0)")
    add_workers(parser)
    add_executor_arguments(parser)
    add_timeout(parser, "timeout_s: sim time an episode may take, s (default: 90)")
    parser.add_argument(
        "--estimator",
        choices=("learned", "oracle"),
        help="run.estimator.type: learned sees the camera as at run time (default: the run "
        "config's, learned in the packaged one); oracle takes the simulator's true mesh",
    )
    parser.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="run.estimator.checkpoint: MeshGAT .safetensors of the learned estimator (default: "
        "the shipped one)",
    )
    parser.add_argument(
        "--materials",
        nargs="+",
        metavar="MATERIAL",
        help="materials: presets or YAML files each episode's fabric is drawn from (default: the "
        "run's cell.fabric)",
    )
    parser.add_argument(
        "--repo-id", help="repo_id: the dataset's LeRobot repo id (default: local/rtff_demos)"
    )
    parser.add_argument(
        "--teleop",
        choices=("keyboard", "spacemouse"),
        help="teleop.device.type: an operator demonstrates with this device instead of the "
        "scripted expert (default: the expert)",
    )
    parser.add_argument(
        "--keys",
        type=Path,
        metavar="FILE",
        help="teleop.device.script: with --teleop keyboard, replay this key script instead of "
        "the terminal (lines TIME KEY [HOLD])",
    )
    add_no_progress(parser, "the progress bar")


def config_from_arguments(args: argparse.Namespace):
    """The collection config of parsed ``rtff collect-demos`` arguments.

    The run section is ``--config`` (or the packaged config); then the flags, then ``--set``.

    Returns:
        The :class:`app.demonstrations.DemoCollectionConfig`.
    """
    from app.config_files import config_from_arguments as resolve
    from app.config_files import flag_names, given_flags, load_config
    from app.demonstrations import DemoCollectionConfig

    base = DemoCollectionConfig(run=load_config(args.config))
    shortcuts = given_flags(args, SHORTCUTS)
    without_file = argparse.Namespace(**{**vars(args), "config": None})
    return resolve(
        without_file,
        shortcuts,
        root=DemoCollectionConfig,
        packaged=None,
        base=base,
        flags=flag_names(SHORTCUTS),
    )


def run(args: argparse.Namespace) -> int:
    """Run ``rtff collect-demos`` from parsed arguments; prints a summary line.

    An interrupt (Ctrl-C) cancels the outstanding episodes and keeps the staged ones: the same
    command resumes.
    """
    from app.demonstrations import collect_demos
    from app.executors import executor_of_arguments

    if args.keys is not None and args.teleop != "keyboard":
        raise ValueError("--keys replays keys of the keyboard: give it with --teleop keyboard")
    config = config_from_arguments(args)
    executor = executor_of_arguments(args, config.workers)
    check_output_folder("--out", args.out)
    announce = (lambda text: print(text, flush=True)) if config.teleop is not None else None
    try:
        summary = collect_demos(
            args.out,
            config,
            progress=not args.no_progress,
            announce=announce,
            executor=executor,
        )
    except KeyboardInterrupt:
        print(
            f"rtff: interrupted; the staged episodes stay in {args.out}: run the same command "
            "to resume",
            file=sys.stderr,
        )
        return 130
    written = summary.recorded
    per_episode = f", {summary.seconds / written:.1f} s per episode" if written else ""
    size = summary.bytes / 1e6
    print(
        f"{summary.episodes} episodes in {summary.root} ({written} recorded in "
        f"{summary.seconds:.1f} s{per_episode}; {summary.frames} frames written, "
        f"{summary.successes} reached the handoff; data {size:.1f} MB, "
        f"{size / max(summary.episodes, 1):.1f} MB per episode)"
    )
    return 0
