"""MAPPO or IPPO on a formation task with BenchMARL: the whole recipe in one file.

The task is :class:`formation_env.training.benchmarl_task.FormationTask` (a formation task
of the registry, e.g. ``Star6-v1``, as a BenchMARL task over the package's PettingZoo
env); this file sets BenchMARL's experiment, algorithm and model configs from
:class:`Args` and runs the experiment. MAPPO's critic reads the env's global ``state()``;
IPPO's reads each robot's own observation. One policy is shared by every robot
(BenchMARL's ``share_policy_params``), as in the project's other recipes.

BenchMARL pins an older TorchRL (``torchrl<0.12``) than the dev extra's, so it goes in its
own venv (from a checkout of the repository; the torch pin keeps the CPU build)::

    python3 -m venv .venv-benchmarl && . .venv-benchmarl/bin/activate
    pip install torch==2.13.0 && pip install -e ".[benchmarl]"
    python examples/benchmarl_mappo.py --task Star6-v1 --algorithm mappo
    python examples/benchmarl_mappo.py --tiny  # a few hundred frames: checks the install

Frames are env steps of one swarm (all its robots act in one frame), BenchMARL's count.
Outputs go to a new folder ``OUT/RUN/`` (``RUN``: ``ALGO_TASK_mlp__ID_DATE``): ``RUN/scalars/*.csv``
(the losses, the rewards and every info of the env: ``success``, ``distance_to_curve``,
...), ``checkpoints/checkpoint_FRAMES.pt`` (restore with BenchMARL's
``Experiment.reload_from_file``), ``config.pkl`` and ``RUN.json`` (the evaluations).
"""

from __future__ import annotations

import argparse
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["ALGORITHMS", "TINY", "Args", "build_experiment", "main", "parse_args", "run"]

#: the algorithms of this recipe: BenchMARL's on-policy actor-critics
ALGORITHMS = ("mappo", "ippo")
#: what ``--tiny`` sets: two iterations of 200 frames on 50-step episodes (about a minute
#: on two cores), enough to run every part of the loop, not to learn
TINY: dict[str, Any] = {
    "frames": 400,
    "frames_per_batch": 200,
    "n_envs": 2,
    "minibatch_size": 100,
    "minibatch_iters": 2,
    "max_cycles": 50,
    "eval_interval": 200,
    "eval_episodes": 1,
}


@dataclass
class Args:
    """Arguments of one BenchMARL run (every field is a flag: ``--frames-per-batch``)."""

    task: str = "Star6-v1"
    """task id (Star6-v1, Ellipse5-v1, ... or a v0 id) or its name"""
    algorithm: str = "mappo"
    """mappo (centralised critic on the global state) or ippo (critic on own observation)"""
    frames: int = 600_000
    """env frames to train for (one frame: one step of one swarm)"""
    frames_per_batch: int = 6000
    """frames collected per iteration (the batch of one PPO update)"""
    n_envs: int = 10
    """swarms stepped side by side by the collector"""
    minibatch_size: int = 400
    """frames per minibatch"""
    minibatch_iters: int = 45
    """minibatches per iteration (BenchMARL's default)"""
    lr: float = 5e-5
    """Adam step size (BenchMARL's default)"""
    max_cycles: int | None = None
    """episode length in steps (default: the task's)"""
    eval_interval: int = 120_000
    """frames between evaluations (a multiple of frames_per_batch; 0: no evaluation)"""
    eval_episodes: int = 4
    """episodes per evaluation"""
    seed: int = 0
    """seed of torch, the policy and the envs"""
    out: str = "runs/benchmarl"
    """output directory; the run goes to a new folder in it"""
    tiny: bool = False
    """tiny budget (the TINY settings over the others): checks the install in about a minute"""

    def __post_init__(self) -> None:
        # here rather than in parse_args, so that Args(tiny=True) in code means the same
        if self.tiny:
            for name, value in TINY.items():
                setattr(self, name, value)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def parse_args(argv: list[str] | None = None) -> Args:
    """:class:`Args` from the command line: one flag per field (its docstring above says what
    it does), ``--tiny`` applying :data:`TINY` over the others."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    for f in dataclasses.fields(Args):
        kind = str(f.type)  # the annotation's text ("int | None"): annotations are lazy here
        if kind == "bool":
            parser.add_argument(_flag(f.name), action="store_true", dest=f.name)
            continue
        convert = int if kind.startswith("int") else float if kind == "float" else str
        choices = ALGORITHMS if f.name == "algorithm" else None
        parser.add_argument(
            _flag(f.name), type=convert, default=f.default, dest=f.name, choices=choices
        )
    return Args(**vars(parser.parse_args(argv)))


def _check(args: Args) -> None:
    """Refuse what BenchMARL would refuse later (or silently round), with the flag's name."""
    if args.algorithm not in ALGORITHMS:
        raise ValueError(f"--algorithm must be one of {ALGORITHMS}, got {args.algorithm!r}")
    for name in ("frames", "frames_per_batch", "n_envs", "minibatch_size", "minibatch_iters"):
        if getattr(args, name) < 1:
            raise ValueError(f"{_flag(name)} must be >= 1, got {getattr(args, name)}")
    if args.frames_per_batch % args.n_envs:
        raise ValueError("--frames-per-batch must be a multiple of --n-envs")
    if args.eval_interval and args.eval_interval % args.frames_per_batch:
        raise ValueError("--eval-interval must be a multiple of --frames-per-batch (or 0)")


def build_experiment(args: Args) -> Any:
    """BenchMARL's ``Experiment`` for ``args`` (not run yet; ``.run()`` trains)."""
    from benchmarl.algorithms import IppoConfig, MappoConfig
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    from formation_env.training.benchmarl_task import FormationTask

    _check(args)
    overrides = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    task = FormationTask(args.task, overrides)
    exp = ExperimentConfig.get_from_yaml()
    exp.max_n_frames = args.frames
    exp.on_policy_collected_frames_per_batch = args.frames_per_batch
    exp.on_policy_n_envs_per_worker = args.n_envs
    exp.on_policy_minibatch_size = args.minibatch_size
    exp.on_policy_n_minibatch_iters = args.minibatch_iters
    exp.lr = args.lr
    exp.evaluation = args.eval_interval > 0
    exp.evaluation_interval = args.eval_interval or args.frames_per_batch
    exp.evaluation_episodes = args.eval_episodes
    exp.render = False  # videos would need pygame and torchvision's video writer
    exp.loggers = ["csv"]  # BenchMARL's default adds wandb
    exp.checkpoint_at_end = True
    exp.save_folder = str(Path(args.out))
    Path(exp.save_folder).mkdir(parents=True, exist_ok=True)  # BenchMARL makes one level only
    algorithm = {"mappo": MappoConfig, "ippo": IppoConfig}[args.algorithm].get_from_yaml()
    return Experiment(
        task=task,
        algorithm_config=algorithm,
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=args.seed,
        config=exp,
    )


def run(args: Args) -> Any:
    """Train as ``args`` says; returns the finished ``Experiment`` (``.folder_name``: outputs)."""
    experiment = build_experiment(args)
    experiment.run()
    return experiment


def main(argv: list[str] | None = None) -> None:
    """Parse the flags, train, and say where the results are."""
    experiment = run(parse_args(argv))
    print(f"done: {experiment.total_frames} frames, results in {experiment.folder_name}")


if __name__ == "__main__":
    main()
