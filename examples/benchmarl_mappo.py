"""MAPPO or IPPO on a formation task with BenchMARL: the whole recipe in one file.

The task is :class:`formation_env.training.benchmarl_task.FormationTask` (a formation task
of the registry, by default ``Star6-v2``, as a BenchMARL task over the package's PettingZoo
env); this file sets BenchMARL's experiment, algorithm and model configs from
:class:`Args` and runs the experiment. MAPPO's critic reads the env's global ``state()``;
IPPO's reads each robot's own observation. One policy is shared by every robot
(BenchMARL's ``share_policy_params``), as in the project's other recipes.

BenchMARL pins an older TorchRL (``torchrl<0.12``) than the dev extra's, so it goes in its
own venv (from a checkout of the repository; the torch pin keeps the CPU build)::

    python3 -m venv .venv-benchmarl && . .venv-benchmarl/bin/activate
    pip install torch==2.13.0 && pip install -e ".[benchmarl]"
    python examples/benchmarl_mappo.py --task Star6-v2 --algorithm mappo
    python examples/benchmarl_mappo.py --tiny  # a few hundred frames: checks the install

Frames are env steps of one swarm (all its robots act in one frame), BenchMARL's count.
Outputs go to a new folder ``OUT/RUN/`` (``RUN``: ``ALGO_TASK_mlp__ID_DATE``): ``RUN/scalars/*.csv``
(the losses, the rewards and every info of the env: ``success``, ``distance_to_curve``,
...), ``checkpoints/checkpoint_FRAMES.pt`` (restore with BenchMARL's
``Experiment.reload_from_file``), ``config.pkl``, ``RUN.json`` (BenchMARL's evaluations) and
``heldout.json``: the trained policy, acting deterministically, through the package's harness
(:func:`formation_env.baselines.evaluate.evaluate`) on ``--heldout-episodes`` seeds from
``--heldout-seed``, which training never resets with.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.baselines.policies import ArrayPolicy

__all__ = [
    "ALGORITHMS",
    "TINY",
    "Args",
    "BenchMARLPolicy",
    "build_experiment",
    "evaluate_heldout",
    "main",
    "parse_args",
    "run",
]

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
    "heldout_episodes": 2,
}


@dataclass
class Args:
    """Arguments of one BenchMARL run (every field is a flag: ``--frames-per-batch``)."""

    task: str = "Star6-v2"
    """task id (Star6-v2, Ellipse5-v2, ...: the v2 reward is the one that learns; v1, v0) or name"""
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
    heldout_episodes: int = 32
    """episodes of the harness's evaluation after training (0: none)"""
    heldout_seed: int = 900_000
    """first seed of that evaluation (training never resets with these)"""
    seed: int = 0
    """seed of torch, the policy and the envs"""
    threads: int = 1
    """torch and simulator (numba) threads (1: small MLPs, batches below the kernels'
    parallel size; spare threads spinning beside each other cost more than they give)"""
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
    names = ("frames", "frames_per_batch", "n_envs", "minibatch_size", "minibatch_iters", "threads")
    for name in names:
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


class BenchMARLPolicy(ArrayPolicy):
    """A trained experiment's policy in the harness's policy interface (a ``BatchPolicy``).

    ``act_batch`` runs the experiment's policy module on the ``(B, N, obs_dim)`` observations
    with deterministic exploration (the mean of BenchMARL's ``TanhNormal``), as BenchMARL's
    own evaluation does; the observations are the env's, which BenchMARL does not transform.
    """

    def __init__(self, env: Any, module: Any, group: str = "robot") -> None:
        super().__init__(env)
        self.module, self.group = module, group

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Nothing to clear: the MLP policy is memoryless."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """``(B, N, obs_dim)`` observations -> ``(B, N, 2)`` actions in [-1, 1]."""
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        x = torch.as_tensor(obs, dtype=torch.float32)
        td = TensorDict({(self.group, "observation"): x}, batch_size=[x.shape[0]])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            action = self.module(td)[self.group, "action"]
        return action.numpy().astype(np.float32)


def evaluate_heldout(args: Args, experiment: Any) -> dict[str, Any]:
    """The package's harness on the held-out seeds; also written to ``RUN/heldout.json``.

    Why beside BenchMARL's own evaluation: that one draws its episodes from the training
    envs' seed stream and reports returns; this one is the benchmark's success criterion on
    fixed seeds, the same numbers every other policy of the project is reported with.
    """
    from formation_env.baselines.evaluate import evaluate

    result = evaluate(
        lambda env: BenchMARLPolicy(env, experiment.policy),
        args.task,
        seeds=args.heldout_seed,
        episodes=args.heldout_episodes,
        max_cycles=args.max_cycles,
        label=f"benchmarl_{args.algorithm}",
    )
    s = result.summary
    out: dict[str, Any] = {
        "task": args.task,
        "algorithm": args.algorithm,
        "frames": int(experiment.total_frames),
        "first_seed": args.heldout_seed,
        "n_episodes": int(s["n_episodes"]),
        "backend": result.backend,
    }
    for k in ("success_rate", "success_rate_ci_low", "success_rate_ci_high", "mean_return"):
        out[k] = s[k]
    for k in ("final_mean_distance", "min_pair_distance"):
        if k in s:
            out[k] = s[k]
    path = Path(experiment.folder_name) / "heldout.json"
    path.write_text(json.dumps(out, indent=2, default=float) + "\n")
    return out


def run(args: Args) -> Any:
    """Train as ``args`` says (then the held-out evaluation, unless ``--heldout-episodes 0``);
    returns the finished ``Experiment`` (``.folder_name``: outputs)."""
    import numba
    import torch

    torch.set_num_threads(args.threads)  # a pool's handoffs cost more than the small matmuls
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    experiment = build_experiment(args)
    experiment.run()
    if args.heldout_episodes > 0:
        experiment.heldout = evaluate_heldout(args, experiment)
    return experiment


def main(argv: list[str] | None = None) -> None:
    """Parse the flags, train, evaluate, and say where the results are."""
    experiment = run(parse_args(argv))
    line = f"done: {experiment.total_frames} frames"
    heldout = getattr(experiment, "heldout", None)
    if heldout is not None:
        line += f", held-out success {heldout['success_rate']:.2f} on {heldout['n_episodes']} seeds"
    print(f"{line}; results in {experiment.folder_name}")


if __name__ == "__main__":
    main()
