"""RLlib PPO with one policy shared by every robot: the recipe for one machine or a cluster.

Run it as ``formation-env train --backend rllib --task Star6-v2 --timesteps 3000000``
(the flags are :class:`Args`'s fields). The same task names as the SB3 recipe
(:mod:`formation_env.training.ppo`); everything the run does is in this file: the arguments
(:class:`Args`), the env (registered by :mod:`formation_env.training.rllib_env`), the
algorithm config (:func:`build_config`, the standard ``PPOConfig`` calls on RLlib's new API
stack), the loop with its metrics, evaluations and checkpoints (:func:`train`).

Two layouts (``--env-layout``), one shared policy either way:

``slots`` (the default, the fast one)
    B swarms × N robots as one Gymnasium ``VectorEnv`` of B·N single-robot slots
    (:mod:`formation_env.training.robot_slots`), stepped by the batched core in one call,
    for RLlib's single-agent env runners; every slot is a robot, so RLlib's one default
    module acts for all robots on their local observations and learns from all their
    rewards. The env runner class is :class:`~formation_env.training.rllib_runner.
    BatchedSlotEnvRunner`, RLlib's own with a batched sampling loop.
``multi_agent`` (the general one)
    The package's PettingZoo ParallelEnv in RLlib's ``ParallelPettingZooEnv``, one agent
    per robot, ``multi_agent(policies={"shared"}, policy_mapping_fn=...)`` mapping every
    robot to one module. Use it for what slots cannot express (several policies, RLlib's
    multi-agent connectors); it samples about 20x slower here.

The PPO loss and the policy are the SB3 recipe's (:func:`build_config`): its reward (the
task's own env reward; on a v2 task the reward that learns), its network, initialisation
and log std, its observation normalisation and fine distance features (inside the RLModule,
:mod:`formation_env.training.rllib_module`), its return-based reward scale (in the learner),
its batch of 64 steps of 32 swarms, minibatch, epochs and annealed learning rate.

Where it runs: by default Ray starts embedded on this machine, bound to the loopback
address, nothing to set up; ``--address auto`` joins the cluster that ``ray start --head``
(and ``ray start --address HEAD:6379`` on the other machines) started.
``--num-env-runners`` sets the sampling processes (0: sample in the driver),
``--num-envs-per-runner`` the swarms each of them steps, ``--env-runner-resource`` places
them on the nodes that offer a custom resource.

Step counts (``total_timesteps``, ``train_batch_size``) count robot steps, as in the SB3
recipe: one env step of an N-robot swarm is N robot steps (RLlib's env steps on the slots,
its agent steps on the multi-agent route).

Outputs in ``OUT/RUN_NAME/``: ``progress.csv`` (one row per iteration), ``eval.csv`` (the
periodic evaluations on held-out seeds, through the package's evaluation harness, with its
keys: :mod:`formation_env.baselines.evaluate`, and the training wall time so far),
TensorBoard logs under ``tb/``, the checkpoints ``checkpoints/last`` and ``final`` (RLlib
checkpoint folders; ``formation-env evaluate --policy rllib:OUT/RUN_NAME/final``).
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.training.hyperparameters import PPOHyperparameters
from formation_env.training.rllib_policy import META_FILE, read_meta

__all__ = [
    "Args",
    "POLICY_ID",
    "ENV_LAYOUTS",
    "SLOTS_MODULE_ID",
    "env_name",
    "module_id",
    "validate_args",
    "run_directory",
    "env_config",
    "build_config",
    "train",
    "TrainResult",
    "plot_run",
]

#: the one policy (RLModule) every robot is mapped to
POLICY_ID = "shared"
#: the id RLlib gives the one module of a single-agent run (its ``DEFAULT_MODULE_ID``)
SLOTS_MODULE_ID = "default_policy"
#: the two ways the recipe shows a task to RLlib (``--env-layout``)
ENV_LAYOUTS = ("slots", "multi_agent")


@dataclass
class Args(PPOHyperparameters):
    """Arguments of one RLlib PPO run (every field is a flag of ``formation-env train
    --backend rllib``)."""

    task: str = "Ellipse5-v2"
    """task id (Ellipse5-v2, Star6-v2, the v1 and v0 ids Star6-v1, Ellipse5-v0, ...) or its name"""
    total_timesteps: int = 6_000_000
    """robot-steps to train for (RLlib's agent steps)"""
    seed: int = 0
    """seed of the run: torch, the env runners' env seeds and the random-shape pool"""
    out: str = "runs"
    """output directory; the run goes to OUT/RUN_NAME/"""
    run_name: str | None = None
    """run name (default: TASK__rllib__sSEED__TIME)"""
    resume: str | None = None
    """an RLlib checkpoint folder to continue from (weights, optimiser, step counts)"""
    address: str | None = None
    """Ray cluster to join ('auto': the one `ray start --head` started); default: start Ray here"""
    num_cpus: int | None = None
    """CPUs of the embedded Ray (default: all; ignored with --address)"""
    env_layout: str = "slots"
    """'slots': the batched route, B*N single-robot slots of one vector env (one shared
    policy; fast); 'multi_agent': the PettingZoo ParallelEnv, one RLlib agent per robot
    (the general route; about 20x slower here)"""
    num_env_runners: int = 0
    """sampling processes (0: sample in the driver, the fastest on one machine, where PPO
    samples and learns in turn; more pay across cores and nodes)"""
    num_envs_per_runner: int = 32
    """envs (swarms) each env runner steps (with 'slots', in one fused call)"""
    env_runner_resource: str | None = None
    """a custom Ray resource each env runner needs one unit of, to place the runners on
    the nodes that offer it (`ray start --resources '{"sampler": 4}'`); default: anywhere"""
    train_max_cycles: int | None = None
    """training episode length in steps (None: the task's own, as evaluation uses)"""
    train_batch_size: int = 12_288
    """robot-steps per iteration (the batch of one PPO update)"""
    minibatch_size: int = 2048
    """minibatch size in robot-steps"""
    num_epochs: int = 4
    """PPO epochs per iteration"""
    learning_rate: float = 1e-3
    """Adam step size (annealed linearly to 0 over the run when anneal_lr)"""
    anneal_lr: bool = True
    """decay the learning rate linearly to 0 over total_timesteps"""
    extra_features: bool = True
    """append the fine distance features tanh(d/0.025) to the observation"""
    norm_obs: bool = True
    """normalise observations with running statistics kept in the module"""
    norm_reward: bool = True
    """scale rewards by the running std of the discounted return, in the learner"""
    log_std_init: float = -0.5
    """initial log std of the Gaussian actions (RLlib's default is 0)"""
    eval_every: int = 10
    """iterations between evaluations on held-out seeds (0: off)"""
    eval_episodes: int = 16
    """held-out evaluation seeds per evaluation"""
    eval_seed_start: int = 900_000
    """first held-out evaluation seed"""
    checkpoint_every: int = 10
    """iterations between resumable checkpoints (0: only the final one)"""
    tensorboard: bool = True
    """write TensorBoard scalars under the run directory"""
    progress_bar: bool = True
    """print one line per iteration"""
    torch_threads: int = 1
    """torch CPU threads of the learner in the driver (1: the small MLP gains nothing from
    more on 2 cores, and idle OpenMP workers spinning beside the env runners cost 3-7x)"""


# ---------------------------------------------------------------------------- checks
_AT_LEAST_ONE = (
    "total_timesteps",
    "torch_threads",
    "num_envs_per_runner",
    "train_batch_size",
    "minibatch_size",
    "num_epochs",
    "eval_episodes",
)
_AT_LEAST_ZERO = (
    "seed",
    "num_env_runners",
    "eval_every",
    "eval_seed_start",
    "checkpoint_every",
)
_POSITIVE = ("learning_rate", "clip_range", "max_grad_norm")
_NON_NEGATIVE = (
    "ent_coef",
    "vf_coef",
)


def _flag(name: str) -> str:
    from formation_env.training.flags import flag_name

    return flag_name(name)


def validate_args(args: Args) -> None:
    """Refuse arguments that cannot train, before Ray starts or a folder is made.

    Raises:
        ValueError: naming the flag, the value and the allowed range; an unknown task; a
            run name that is not one folder name.
        FileNotFoundError: ``resume`` names no RLlib checkpoint folder.
    """
    from formation_env.training.flags import check_ranges

    check_ranges(
        args,
        at_least_one=_AT_LEAST_ONE,
        at_least_zero=_AT_LEAST_ZERO,
        positive=_POSITIVE,
        non_negative=_NON_NEGATIVE,
    )
    if not (math.isfinite(args.gamma) and 0.0 < args.gamma <= 1.0):
        raise ValueError(f"--gamma must be in (0, 1], got {args.gamma!r}")
    if not (math.isfinite(args.gae_lambda) and 0.0 <= args.gae_lambda <= 1.0):
        raise ValueError(f"--gae-lambda must be in [0, 1], got {args.gae_lambda!r}")
    if args.env_layout not in ENV_LAYOUTS:
        raise ValueError(
            f"--env-layout must be one of {list(ENV_LAYOUTS)}, got {args.env_layout!r}"
        )
    n = _n_robots(args.task)  # an unknown task fails here, listing the known ones
    if args.env_layout == "slots":
        if args.minibatch_size > args.train_batch_size:
            raise ValueError(
                f"--minibatch-size ({args.minibatch_size}) must not exceed --train-batch-size "
                f"({args.train_batch_size})"
            )
    elif args.minibatch_size * n > args.train_batch_size:
        raise ValueError(
            f"--minibatch-size ({args.minibatch_size}) must not exceed --train-batch-size "
            f"({args.train_batch_size}) / robots ({n}): on the multi_agent layout RLlib "
            "checks it against the batch's env steps"
        )
    if args.num_cpus is not None and args.num_cpus < 1:
        raise ValueError(f"--num-cpus must be an integer >= 1, got {args.num_cpus!r}")
    if not args.net_arch or any(int(h) < 1 for h in args.net_arch):
        raise ValueError(f"--net-arch needs layer sizes >= 1, got {list(args.net_arch)}")
    name = args.run_name
    if name is not None and (name in ("", ".", "..") or os.path.basename(name) != name):
        raise ValueError(f"--run-name must be a single folder name inside --out, got {name!r}")
    if args.resume is not None and not (Path(args.resume) / "rllib_checkpoint.json").is_file():
        raise FileNotFoundError(f"--resume {args.resume!r} is not an RLlib checkpoint folder")


def _n_robots(task: str) -> int:
    from formation_env.config import TaskConfig
    from formation_env.training.ppo import task_env_kwargs

    return TaskConfig.from_kwargs(**task_env_kwargs(task)).n_robots


def run_directory(args: Args) -> Path:
    """``OUT/RUN_NAME``, or the resumed run's folder when resuming ``RUN/checkpoints/last``."""
    if args.resume:
        ckpt = Path(args.resume).resolve()
        if ckpt.parent.name == "checkpoints":
            return ckpt.parent.parent
    name = args.run_name or f"{args.task}__rllib__s{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"
    return Path(args.out) / name


# ---------------------------------------------------------------------------- config
def env_config(args: Args, pool_seed: int | None = None) -> dict[str, Any]:
    """The ``env_config`` of the run's RLlib env (:func:`env_name`).

    The reward is the task's own (the one ``evaluate`` reports as ``mean_return``), and so
    is the episode length unless ``--train-max-cycles`` is given.
    """
    out: dict[str, Any] = {
        "task": args.task,
        "pool_seed": args.seed if pool_seed is None else pool_seed,
    }
    if args.train_max_cycles is not None:
        out["max_cycles"] = args.train_max_cycles
    return out


def env_name(args: Args) -> str:
    """The RLlib env name of the run's layout (:mod:`formation_env.training.rllib_env`)."""
    from formation_env.training.rllib_env import MULTI_AGENT_ENV, ROBOT_SLOTS_ENV

    return ROBOT_SLOTS_ENV if args.env_layout == "slots" else MULTI_AGENT_ENV


def module_id(args: Args) -> str:
    """The id of the shared RLModule: RLlib's single-agent default on the robot slots,
    :data:`POLICY_ID` on the multi-agent route."""
    return SLOTS_MODULE_ID if args.env_layout == "slots" else POLICY_ID


def _policy_mapping(agent_id: Any, episode: Any = None, **kwargs: Any) -> str:
    """Every robot acts with the one shared policy."""
    return POLICY_ID


def build_config(args: Args) -> Any:
    """The ``PPOConfig`` of the run (new API stack; one RLModule shared by every robot).

    The PPO loss is set up as the SB3 recipe's: no KL penalty (``use_kl_loss=False``), no
    value-loss clipping, a state-independent log std (``free_log_std``), separate actor
    and critic networks, the learning rate annealed linearly to 0 over the run.
    """
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec

    n = _n_robots(args.task)
    slots = args.env_layout == "slots"
    # RLlib's batch counts env steps: on the slots, one per robot; multi-agent, one per swarm
    batch_env_steps = args.train_batch_size if slots else max(1, args.train_batch_size // n)
    envs_per_runner = args.num_envs_per_runner * (n if slots else 1)
    per_step = max(1, args.num_env_runners) * envs_per_runner
    lr: Any = args.learning_rate
    if args.anneal_lr:
        lr = [[0, args.learning_rate], [args.total_timesteps, 0.0]]
    # the robot slots clip actions to the box themselves, in one call per step: RLlib's
    # clip/unsquash connector would do it slot by slot (a third of the sampling time here)
    config = PPOConfig().environment(
        env_name(args),
        env_config=env_config(args),
        clip_actions=not slots,
        normalize_actions=not slots,
    )
    runners: dict[str, Any] = {}
    if slots:
        from formation_env.training.rllib_runner import BatchedSlotEnvRunner

        runners["gym_env_vectorize_mode"] = "vector_entry_point"
        runners["env_runner_cls"] = BatchedSlotEnvRunner
    else:
        config = config.multi_agent(policies={POLICY_ID}, policy_mapping_fn=_policy_mapping)
    model_config: dict[str, Any] = dataclasses.asdict(
        DefaultModelConfig(
            fcnet_hiddens=list(args.net_arch),
            fcnet_activation="tanh",
            vf_share_layers=False,
            free_log_std=True,
        )
    )
    from formation_env.training.policy import fine_feature_columns
    from formation_env.training.rllib_module import ObsNormPPOLearner, ObsNormPPOModule

    model_config |= {
        "log_std_init": args.log_std_init,
        "fine_feature_columns": list(fine_feature_columns()) if args.extra_features else [],
        "norm_obs": bool(args.norm_obs),
        "norm_reward": bool(args.norm_reward),
    }
    learner = {"learner_class": ObsNormPPOLearner}
    module = {"module_class": ObsNormPPOModule}
    return (
        config.env_runners(
            num_env_runners=args.num_env_runners,
            num_envs_per_env_runner=envs_per_runner,
            rollout_fragment_length=max(1, math.ceil(batch_env_steps / per_step)),
            # RLlib drops a runner's samples after 60 s by default: on a loaded machine that
            # silently loses whole iterations
            sample_timeout_s=600.0,
            custom_resources_per_env_runner=(
                {args.env_runner_resource: 1} if args.env_runner_resource else {}
            ),
            **runners,
        )
        .training(
            train_batch_size_per_learner=batch_env_steps,
            minibatch_size=args.minibatch_size,
            num_epochs=args.num_epochs,
            lr=lr,
            gamma=args.gamma,
            lambda_=args.gae_lambda,
            clip_param=args.clip_range,
            entropy_coeff=args.ent_coef,
            vf_loss_coeff=args.vf_coef,
            vf_clip_param=float("inf"),
            use_kl_loss=False,
            grad_clip=args.max_grad_norm,
            **learner,
        )
        .rl_module(model_config=model_config, rl_module_spec=RLModuleSpec(**module))
        .debugging(seed=args.seed)
        # Restarting a failed env runner pays on a cluster, where a node can go away; on one
        # machine a crashed runner is a bug to see, and with restarts on Ray logs an
        # error-level line on every run ("E core_worker.cc: ... max_restarts > 0", its
        # issue 53727) that reads like a failure
        .fault_tolerance(restart_failed_env_runners=args.address is not None)
    )


# ---------------------------------------------------------------------------- loop
@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        run_dir: the run's directory.
        final_path: the final RLlib checkpoint folder.
        wall_s: wall time of the training iterations in seconds.
        num_timesteps: robot-steps sampled (cumulative over resumes).
        iterations: training iterations done (cumulative).
        history: the periodic evaluations (``robot_steps``, ``success_rate`` ...).
    """

    run_dir: Path
    final_path: Path
    wall_s: float
    num_timesteps: int
    iterations: int
    history: list[dict[str, float]] = field(default_factory=list)


def _append_csv(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    with path.open("a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(row))
        if new:
            writer.writeheader()
        writer.writerow(row)


def _save(algo: Any, path: Path, meta: dict[str, Any]) -> Path:
    """An RLlib checkpoint folder with the task beside it (written last: a folder with the
    file is complete)."""
    algo.save_to_path(str(path.resolve()))
    tmp = path / f".{META_FILE}.part"
    tmp.write_text(json.dumps(meta, indent=1))
    os.replace(tmp, path / META_FILE)
    return path


def _evaluate(algo: Any, args: Args) -> dict[str, float]:
    """The shared policy on held-out seeds, through the package's evaluation harness: its
    summary means, the keys of the SB3 recipe's periodic evaluation too
    (:data:`~formation_env.baselines.evaluate.SUMMARY_KEYS`)."""
    from formation_env.baselines.evaluate import evaluate, summary_means
    from formation_env.training.ppo import task_env_kwargs
    from formation_env.training.rllib_policy import RLlibPolicy

    module = algo.get_module(module_id(args))
    kwargs = task_env_kwargs(args.task, pool_seed=args.seed + 1)
    seeds = list(range(args.eval_seed_start, args.eval_seed_start + args.eval_episodes))
    res = evaluate(lambda env: RLlibPolicy(module, env), kwargs, seeds)
    return summary_means(res.summary)


def _counters(result: dict[str, Any], args: Args) -> tuple[int, int]:
    """(robot-steps, swarm steps) sampled over the algorithm's lifetime (restored on resume).

    On the slots an RLlib env step is one robot's step; multi-agent it is one swarm's.
    """
    runners = result.get("env_runners", {})
    env = int(runners.get("num_env_steps_sampled_lifetime", 0) or 0)
    if args.env_layout == "slots":
        return env, env // _n_robots(args.task)
    robot = int(runners.get("num_module_steps_sampled_lifetime", {}).get(POLICY_ID, 0) or 0)
    return robot, env


def _robot_return(result: dict[str, Any], args: Args) -> float:
    """Mean per-robot episode return of the iteration's finished episodes (NaN if none)."""
    runners = result.get("env_runners", {})
    if args.env_layout == "slots":  # every slot's episode is one robot's
        value = runners.get("episode_return_mean")
        return float(value) if value is not None else math.nan
    per_agent = runners.get("agent_episode_returns_mean", {})
    return float(np.mean(list(per_agent.values()))) if per_agent else math.nan


def train(args: Args) -> TrainResult:
    """Run (or resume) one RLlib PPO run; write metrics, evaluations and checkpoints."""
    import torch

    from formation_env.ray_backend import init_ray
    from formation_env.training.rllib_env import register_rllib_envs

    validate_args(args)
    torch.set_num_threads(args.torch_threads)
    run_dir = run_directory(args)
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "args.json").write_text(json.dumps(dataclasses.asdict(args), indent=1))
    init_ray(args.address, args.num_cpus)
    register_rllib_envs()
    algo = build_config(args).build_algo()
    if args.resume:
        algo.restore_from_path(str(Path(args.resume).resolve()))
    writer = None
    if args.tensorboard:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run_dir / "tb"))
    meta = {
        "task": args.task,
        "env_config": env_config(args),
        "env_layout": args.env_layout,
        "policy_id": module_id(args),
    }
    history: list[dict[str, float]] = []
    robot_steps = int(read_meta(args.resume).get("robot_steps", 0)) if args.resume else 0
    wall = 0.0
    try:
        while robot_steps < args.total_timesteps:
            t0 = time.perf_counter()
            result = algo.train()
            wall += time.perf_counter() - t0
            robot_steps, env_steps = _counters(result, args)
            it = int(algo.iteration)
            row = {
                "iteration": it,
                "robot_steps": robot_steps,
                "swarm_steps": env_steps,
                "robot_return_mean": _robot_return(result, args),
                "wall_s": round(wall, 3),
            }
            _append_csv(run_dir / "progress.csv", row)
            if writer is not None:
                if math.isfinite(row["robot_return_mean"]):
                    writer.add_scalar(
                        "rollout/robot_return_mean", row["robot_return_mean"], robot_steps
                    )
            if args.progress_bar:
                print(
                    f"iter {it}: {robot_steps} robot-steps, return "
                    f"{row['robot_return_mean']:.2f} per robot, {wall:.0f} s",
                    flush=True,
                )
            last = robot_steps >= args.total_timesteps
            if args.eval_every and (it % args.eval_every == 0 or last):
                ev = {
                    "iteration": it,
                    "robot_steps": robot_steps,
                    "train_wall_s": round(wall, 3),  # the iterations' wall, no evaluation
                    **_evaluate(algo, args),
                }
                history.append(ev)
                _append_csv(run_dir / "eval.csv", ev)
                if writer is not None:
                    for k, v in ev.items():
                        writer.add_scalar(f"eval/{k}", v, robot_steps)
            if args.checkpoint_every and it % args.checkpoint_every == 0:
                _save(algo, run_dir / "checkpoints" / "last", {**meta, "robot_steps": robot_steps})
        final = _save(algo, run_dir / "final", {**meta, "robot_steps": robot_steps})
        if args.checkpoint_every:
            _save(algo, run_dir / "checkpoints" / "last", {**meta, "robot_steps": robot_steps})
        iterations = int(algo.iteration)
    finally:
        if writer is not None:
            writer.close()
        algo.stop()
    return TrainResult(run_dir, final, wall, robot_steps, iterations, history)


def plot_run(run_dir: str | os.PathLike[str], path: str | os.PathLike[str]) -> None:
    """The learning curve of a run: training return per robot and held-out success.

    Args:
        run_dir: the run's folder (its ``progress.csv`` and, if evaluated, ``eval.csv``).
        path: the PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    def rows(name: str) -> list[dict[str, str]]:
        f = Path(run_dir) / name
        if not f.is_file():
            return []
        with f.open(newline="") as fh:
            return list(csv.DictReader(fh))

    progress, evals = rows("progress.csv"), rows("eval.csv")
    if not progress:
        raise FileNotFoundError(f"{run_dir} has no progress.csv")
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    x = [int(r["robot_steps"]) / 1e6 for r in progress]
    ax.plot(x, [float(r["robot_return_mean"]) for r in progress], color="C0", lw=1)
    ax.set_xlabel("robot-steps (millions)")
    ax.set_ylabel("training return per robot", color="C0")
    if evals:
        right = ax.twinx()
        ex = [int(r["robot_steps"]) / 1e6 for r in evals]
        right.plot(ex, [float(r["success_rate"]) for r in evals], "o-", color="C3", ms=3)
        right.plot(ex, [float(r["final_mean_distance"]) for r in evals], "s--", color="C2", ms=3)
        right.set_ylabel("held-out: success (o), final distance (s)")
        right.set_ylim(bottom=0)
    ax.set_title(f"RLlib PPO: {Path(run_dir).name}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
