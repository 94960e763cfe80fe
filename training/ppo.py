"""PPO with one policy shared by every robot: the single-file recipe (CleanRL style).

Run it as ``formation-env train --task ellipse5 --timesteps 3000000 --seed 0 --out runs/``
(the flags are :class:`Args`'s fields). Everything the run does is in this file, top to
bottom: the arguments (:class:`Args`, one docstring per field), the tasks, the
environment (:func:`make_env`), the seeding block, the model, the callbacks, and the
final save.

Parameter sharing: every robot of every swarm is one slot of an SB3 ``VecEnv``
(:class:`formation_env.training.vec_adapter.FormationSB3VecEnv`), so PPO's single
actor-critic acts for all robots with their local observations and learns from all their
rewards. Robots are interchangeable in this task, so sharing is both the natural
inductive bias and what makes a policy trained on N robots run on any N.

A step count (``total_timesteps``, ``eval_freq`` ...) counts *robot* steps, SB3's unit
(one step of one slot).
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from formation_env import rewards
from formation_env.training.hyperparameters import PPOHyperparameters

__all__ = [
    "Args",
    "CRITICS",
    "task_env_kwargs",
    "make_env",
    "build_model",
    "train",
    "TrainResult",
    "field_docs",
    "validate_args",
    "run_directory",
]


@dataclass
class Args(PPOHyperparameters):
    """Arguments of one PPO run (every field is a ``--flag`` of ``formation-env train``)."""

    task: str = "Ellipse5-v2"
    """task id (Ellipse5-v2, Star6-v2, Star6Chain-v2, RandomShape-v2, the v1 and v0 ids
    Star6-v1, Star6-v0, ...) or its name (ellipse5_v2, random, ...)"""
    total_timesteps: int = 6_000_000
    """robot-steps to train for (SB3 counts one step of one robot slot)"""
    seed: int = 0
    """seed of everything: torch, the SB3 seeding helper and the per-swarm env Generators"""
    out: str = "runs"
    """output directory; the run goes to OUT/RUN_NAME/"""
    run_name: str | None = None
    """run name (default: TASK__ppo__sSEED__TIME)"""
    resume: str | None = None
    """a checkpoint zip to continue from (weights, Adam state, VecNormalize, step count)"""
    num_swarms: int = 32
    """swarms simulated together; num_envs = num_swarms x n_robots slots"""
    train_max_cycles: int | None = None
    """training episode length in steps (None: the task's own, as evaluation uses)"""
    n_steps: int = 64
    """rollout length per slot; a rollout holds n_steps x num_envs samples"""
    batch_size: int = 2048
    """minibatch size"""
    n_epochs: int = 4
    """PPO epochs per rollout"""
    learning_rate: float = 1e-3
    """Adam step size (annealed linearly to 0 when anneal_lr)"""
    anneal_lr: bool = True
    """decay the learning rate linearly over the run"""
    target_kl: float | None = None
    """early stop of the epochs at this KL (None: off)"""
    critic: str = "local"
    """'local' (the critic sees the robot's observation) or 'central' (MAPPO-style: it also
    sees the swarm state, the actor does not)"""
    train_sizes: tuple[int, ...] = ()
    """train on a mix of swarm sizes (robots per swarm, e.g. 3 6 12 24); empty: the task's N"""
    log_std_init: float = -0.5
    """initial log std of the Gaussian actions"""
    norm_obs: bool = True
    """normalise observations with running statistics (stored in the checkpoint)"""
    norm_reward: bool = True
    """scale rewards by the running std of the discounted return"""
    w_distance: float | None = None
    """reward weight of the distance term (None: the task's weight; every w_ flag below too)"""
    w_spring: float | None = None
    """reward weight of the spring term"""
    w_collision: float | None = None
    """reward weight of the collision term (contacts closer than 2 radii = 0.05)"""
    w_effort: float | None = None
    """reward weight of the effort term"""
    w_tracking: float | None = None
    """reward weight of the phase-2 tracking term"""
    w_geometric: float | None = None
    """reward weight of minus the geometric distance to the curve"""
    w_precision: float | None = None
    """reward weight of the precision bonus exp(-distance/0.01)"""
    w_proximity: float | None = None
    """reward weight of the proximity penalty of the two nearest robots closer than 0.06"""
    w_spacing: float | None = None
    """reward weight of the spacing term (the link error along the curve; formation tasks)"""
    w_spacing_precision: float | None = None
    """reward weight of the bonus exp(-link error/(tolerance/2)) (formation tasks)"""
    extra_features: bool = True
    """append fine-scale distance features tanh(d/0.025) to the observation"""
    eval_freq: int = 500_000
    """robot-steps between evaluations on held-out seeds (0: off)"""
    eval_episodes: int = 16
    """held-out evaluation seeds per evaluation"""
    eval_seed_start: int = 900_000
    """first held-out evaluation seed (the results table uses other seeds)"""
    checkpoint_freq: int = 1_000_000
    """robot-steps between resumable checkpoints (0: off)"""
    progress_bar: bool = True
    """show a tqdm progress bar"""
    tensorboard: bool = True
    """write TensorBoard logs under the run directory"""
    torch_threads: int = 1
    """torch CPU threads (1: the small MLP gains nothing from more on 2 cores)"""
    env_threads: int = 1
    """numba threads of the simulator (1: a PPO batch is far below the kernel's parallel
    size, and idle OpenMP workers spinning beside torch made training 7x slower on a busy
    machine)"""
    verbose: int = 0
    """SB3 verbosity"""


def field_docs(cls: type = Args) -> dict[str, str]:
    """The docstring under each field of ``cls`` (for ``--help``)."""
    from formation_env.training.flags import field_docs as docs_of

    return docs_of(cls)


# ---------------------------------------------------------------------------- checks
#: the critics :func:`build_model` knows
CRITICS = ("local", "central")
#: fields that must be integers >= 1
_AT_LEAST_ONE = (
    "total_timesteps",
    "num_swarms",
    "n_steps",
    "n_epochs",
    "eval_episodes",
    "torch_threads",
    "env_threads",
)
#: fields that must be integers >= 0
_AT_LEAST_ZERO = ("seed", "eval_freq", "eval_seed_start", "checkpoint_freq", "verbose")
#: float fields that must be finite and > 0
_POSITIVE = ("learning_rate", "clip_range", "max_grad_norm")
#: float fields that must be finite and >= 0
_NON_NEGATIVE = ("ent_coef", "vf_coef")
#: the reward-weight fields: ``w_<term>`` for every term of :mod:`formation_env.rewards`
WEIGHT_FIELDS: dict[str, str] = {
    f"w_{term}": term for term in (*rewards.TERM_NAMES, *rewards.SPACING_TERMS)
}
#: former spellings of weight flags (the training-only shaping terms are env terms now)
WEIGHT_ALIASES: dict[str, tuple[str, ...]] = {
    "w_geometric": ("--shape-geometric",),
    "w_precision": ("--shape-precision",),
    "w_proximity": ("--shape-proximity",),
    "w_spacing_precision": ("--shape-spacing-precision",),
}


def _flag(name: str) -> str:
    from formation_env.training.flags import flag_name

    return flag_name(name)


def validate_args(args: Args) -> None:
    """Refuse arguments that cannot train, before anything is created or computed.

    Why here: a bad value otherwise surfaces minutes later inside SB3 or torch as a
    traceback, or silently trains nothing (``total_timesteps = 0``), and the run folder
    would already exist.

    Raises:
        ValueError: naming the flag, the value and the allowed range; an unknown task;
            a run name that is not a single folder name inside ``out``.
        FileNotFoundError: ``resume`` names no file.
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
    if not math.isfinite(args.log_std_init):
        raise ValueError(f"--log-std-init must be finite, got {args.log_std_init!r}")
    if args.target_kl is not None and not (math.isfinite(args.target_kl) and args.target_kl > 0):
        raise ValueError(f"--target-kl must be a finite number > 0 or None, got {args.target_kl!r}")
    if (
        isinstance(args.batch_size, bool)
        or not isinstance(args.batch_size, int)
        or (args.batch_size < 2)
    ):
        raise ValueError(
            f"--batch-size must be an integer >= 2 (advantages are normalised per minibatch), "
            f"got {args.batch_size!r}"
        )
    if not args.net_arch or any(int(h) < 1 for h in args.net_arch):
        raise ValueError(f"--net-arch needs layer sizes >= 1, got {list(args.net_arch)}")
    if args.critic not in CRITICS:
        raise ValueError(f"--critic must be one of {list(CRITICS)}, got {args.critic!r}")
    if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in args.train_sizes):
        raise ValueError(f"--train-sizes must be integers >= 1, got {list(args.train_sizes)}")
    if args.train_sizes and args.critic == "central":
        raise ValueError(
            "--critic central needs one swarm size (the swarm state has N·obs_dim + 1 values), "
            f"got --train-sizes {list(args.train_sizes)}"
        )
    name = args.run_name
    if name is not None and (
        name in ("", ".", "..")
        or os.path.basename(name) != name
        or os.path.isabs(name)
        or "/" in name
        or "\\" in name
    ):
        raise ValueError(f"--run-name must be a single folder name inside --out, got {name!r}")
    if args.train_max_cycles is not None and (
        isinstance(args.train_max_cycles, bool)
        or not isinstance(args.train_max_cycles, int)
        or args.train_max_cycles < 1
    ):
        raise ValueError(
            f"--train-max-cycles must be an integer >= 1 or None, got {args.train_max_cycles!r}"
        )
    for name in WEIGHT_FIELDS:
        w = getattr(args, name)
        ok = w is None or (
            isinstance(w, (int, float)) and not isinstance(w, bool) and math.isfinite(w) and w >= 0
        )
        if not ok:
            raise ValueError(f"{_flag(name)} must be a finite number >= 0 or None, got {w!r}")
    task_kwargs = task_env_kwargs(args.task)  # an unknown task fails here, listing them
    if task_kwargs.get("spacing") is None:
        for name in ("w_spacing", "w_spacing_precision"):
            if getattr(args, name):
                raise ValueError(
                    f"{_flag(name)} needs a task with a spacing (a v1 or v2 task), "
                    f"got {args.task!r}"
                )
    if args.resume:
        from formation_env.training.policy import check_checkpoint

        check_checkpoint(args.resume)


def run_directory(args: Args) -> Path:
    """Where the run's files go: ``OUT/RUN_NAME``, or the resumed run's own folder.

    Resuming ``RUN/checkpoints/last.zip`` continues in ``RUN``; a checkpoint anywhere else
    (a shipped one included) starts a new run folder under ``out``.
    """
    from formation_env.training.policy import resolve_checkpoint, shipped_checkpoint_dir

    if args.resume:
        resume_path = resolve_checkpoint(args.resume)
        parent = resume_path.parent
        if parent.name == "checkpoints" and parent.resolve() != shipped_checkpoint_dir():
            return parent.parent
    name = args.run_name or f"{args.task}__ppo__s{args.seed}__{time.strftime('%Y%m%d-%H%M%S')}"
    return Path(args.out) / name


def _write_json_atomic(path: Path, doc: Any) -> None:
    tmp = path.with_name(f".{path.name}.part")
    try:
        tmp.write_text(json.dumps(doc, indent=1))
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


# ---------------------------------------------------------------------------- tasks
def task_env_kwargs(task: str, pool_seed: int = 0) -> dict[str, Any]:
    """Env keyword arguments of a task name or id (:mod:`formation_env.task.registry`).

    A random-shape task trains on a :class:`~formation_env.shapes.ShapePool` of 256 of its
    random shapes, seeded by ``pool_seed``, instead of the env's default pool (same
    distribution; the training and the evaluation pools are disjoint by seed).
    """
    from formation_env.baselines.tasks import resolve_task
    from formation_env.shapes import ShapePool
    from formation_env.task.registry import random_shape_sampler

    _, kwargs = resolve_task(task)
    if kwargs.get("shape_sampler") is random_shape_sampler:
        kwargs["shape_sampler"] = ShapePool(256, seed=pool_seed, n_harmonics=7)
    return kwargs


def _reward_weights(args: Args) -> dict[str, float]:
    """The weights given on the command line (``--w-<term>``), to change only those terms
    of the task's own reward; the terms not given keep the task's weights."""
    return {
        term: float(getattr(args, name))
        for name, term in WEIGHT_FIELDS.items()
        if getattr(args, name) is not None
    }


def task_config(args: Args, pool_seed: int | None = None, **changes: Any) -> Any:
    """The task the run trains on: the registered task, the ``--w-`` weights over its
    reward, and ``changes`` (e.g. the training episode length)."""
    from formation_env.config import TaskConfig

    kwargs = task_env_kwargs(args.task, pool_seed=args.seed if pool_seed is None else pool_seed)
    config = TaskConfig.from_kwargs(**kwargs)
    return TaskConfig.from_kwargs(config=config, reward_weights=_reward_weights(args), **changes)


def _jsonable(kwargs: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in kwargs.items():
        out[k] = v if isinstance(v, (str, int, float, bool, type(None), list, tuple)) else repr(v)
    return out


# ---------------------------------------------------------------------------- env
def make_env(args: Args, seed: int | None = None) -> Any:
    """The training VecEnv: adapter (one slot per robot) → VecMonitor → VecNormalize.

    VecMonitor reports SB3's ``rollout/ep_rew_mean`` (raw per-robot returns, before
    normalisation); VecNormalize sits outermost so the policy sees normalised inputs.
    """
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from formation_env.config import TaskConfig
    from formation_env.training.mixed_sizes import MixedSizeVecEnv, split_swarms
    from formation_env.training.vec_adapter import FormationSB3VecEnv

    changes = {} if args.train_max_cycles is None else {"max_cycles": args.train_max_cycles}
    config = task_config(args, **changes)
    common = {"extra_features": args.extra_features, "central_state": args.critic == "central"}
    if args.train_sizes:
        counts = split_swarms(args.num_swarms, args.train_sizes)
        parts = [
            FormationSB3VecEnv(
                num_swarms=b, config=TaskConfig.from_kwargs(config=config, n_robots=int(n)),
                **common,
            )
            for n, b in zip(args.train_sizes, counts)
        ]  # fmt: skip
        venv: Any = MixedSizeVecEnv(parts, seed=seed)
    else:
        venv = FormationSB3VecEnv(num_swarms=args.num_swarms, seed=seed, config=config, **common)
    venv = VecMonitor(venv)
    return VecNormalize(
        venv, norm_obs=args.norm_obs, norm_reward=args.norm_reward, gamma=args.gamma, clip_obs=10.0
    )


def _eval_config(args: Args) -> Any:
    return task_config(args, pool_seed=args.seed + 1)


def build_model(args: Args, venv: Any, tensorboard_log: str | None = None) -> Any:
    """A fresh PPO on ``venv`` with the recipe's hyperparameters."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.utils import ConstantSchedule, LinearSchedule

    lr = (
        LinearSchedule(args.learning_rate, 0.0, 1.0)
        if args.anneal_lr
        else ConstantSchedule(args.learning_rate)
    )
    arch = list(args.net_arch)
    policy: Any = "MlpPolicy"
    extra_kwargs: dict[str, Any] = {}
    if args.critic == "central":
        from formation_env.training.central_critic import CentralCriticPolicy

        policy = CentralCriticPolicy
        extra_kwargs["local_dim"] = int(venv.get_attr("local_dim", 0)[0])
    return PPO(
        policy,
        venv,
        learning_rate=lr,
        n_steps=args.n_steps,
        batch_size=args.batch_size,
        n_epochs=args.n_epochs,
        gamma=args.gamma,
        gae_lambda=args.gae_lambda,
        clip_range=args.clip_range,
        ent_coef=args.ent_coef,
        vf_coef=args.vf_coef,
        max_grad_norm=args.max_grad_norm,
        target_kl=args.target_kl,
        policy_kwargs={
            "net_arch": {"pi": arch, "vf": arch},
            "activation_fn": torch.nn.Tanh,
            "log_std_init": args.log_std_init,
            **extra_kwargs,
        },
        tensorboard_log=tensorboard_log,
        seed=args.seed,
        device="cpu",
        verbose=args.verbose,
    )


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        run_dir: the run's directory.
        final_path: the final checkpoint (``final.zip``).
        best_path: the best checkpoint on the held-out evaluation seeds, if evaluated.
        wall_s: training wall time in seconds (``learn`` only).
        num_timesteps: robot-steps done (cumulative over resumes).
        history: the periodic evaluations.
        model: the trained PPO model.
    """

    run_dir: Path
    final_path: Path
    best_path: Path | None
    wall_s: float
    num_timesteps: int
    history: list[dict[str, float]] = field(default_factory=list)
    model: Any = None


def _restore_vecnormalize(venv: Any, stats: dict[str, Any] | None) -> None:
    if not stats:
        return
    venv.obs_rms.mean = np.asarray(stats["obs_rms"]["mean"], dtype=np.float64)
    venv.obs_rms.var = np.asarray(stats["obs_rms"]["var"], dtype=np.float64)
    venv.obs_rms.count = float(stats["obs_rms"]["count"])
    venv.ret_rms.mean = np.float64(stats["ret_rms"]["mean"])
    venv.ret_rms.var = np.float64(stats["ret_rms"]["var"])
    venv.ret_rms.count = float(stats["ret_rms"]["count"])


def train(args: Args) -> TrainResult:
    """Run (or resume) one PPO training run and save its checkpoints."""
    import numba
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.utils import set_random_seed

    from formation_env.training.callbacks import (
        CheckpointCallback,
        FormationMetricsCallback,
        PeriodicEvalCallback,
        ProgressBarCallback,
        save_checkpoint,
    )
    from formation_env.training.policy import read_extras, resolve_checkpoint

    validate_args(args)
    # ------------------------------------------------------------ seeding block
    # torch, numpy's legacy global state (used inside SB3) and python's random, then the
    # per-swarm env Generators (SeedSequence(seed) children, via PPO(seed=...) -> env.seed)
    torch.set_num_threads(max(1, args.torch_threads))
    numba.set_num_threads(max(1, min(args.env_threads, numba.config.NUMBA_NUM_THREADS)))
    set_random_seed(args.seed)
    torch.manual_seed(args.seed)

    # ------------------------------------------------------------ run directory
    resume_path = resolve_checkpoint(args.resume) if args.resume else None
    run_dir = run_directory(args)
    run_dir.mkdir(parents=True, exist_ok=True)
    _write_json_atomic(run_dir / "args.json", dataclasses.asdict(args))
    meta = {
        "task": args.task,
        "env_kwargs": _jsonable(task_env_kwargs(args.task)),
        "args": dataclasses.asdict(args),
        "extra_features": bool(args.extra_features),
    }

    # ------------------------------------------------------------ env and model
    venv = make_env(args, seed=args.seed)
    if args.critic == "central":
        local_dim = int(venv.get_attr("local_dim", 0)[0])
        meta["central_critic"] = {
            "local_dim": local_dim,
            "state_dim": int(venv.observation_space.shape[0]) - local_dim,
        }
    tb = str(run_dir / "tb") if args.tensorboard else None
    if resume_path is not None:
        model = PPO.load(resume_path, env=venv, device="cpu", tensorboard_log=tb)
        _restore_vecnormalize(venv, read_extras(resume_path).get("vecnormalize"))
        model.set_random_seed(args.seed + model.num_timesteps)
        venv.seed(args.seed + model.num_timesteps)
        model._last_obs = None  # force a reset with the restored statistics
    else:
        model = build_model(args, venv, tb)
    done = int(model.num_timesteps)
    remaining = max(0, int(args.total_timesteps) - done)

    # ------------------------------------------------------------ callbacks
    callbacks: list[Any] = [FormationMetricsCallback()]
    evaluator = None
    if args.eval_freq > 0:
        seeds = range(args.eval_seed_start, args.eval_seed_start + args.eval_episodes)
        evaluator = PeriodicEvalCallback(
            _eval_config(args),
            seeds,
            args.eval_freq,
            best_path=run_dir / "best.zip",
            csv_path=run_dir / "eval.csv",
            meta=meta,
            extra_features=args.extra_features,
        )
        evaluator.verbose = args.verbose
        callbacks.append(evaluator)
    if args.checkpoint_freq > 0:
        callbacks.append(CheckpointCallback(args.checkpoint_freq, run_dir / "checkpoints", meta))
    if args.progress_bar:
        callbacks.append(ProgressBarCallback(args.total_timesteps))

    # ------------------------------------------------------------ learn
    t0 = time.perf_counter()
    if remaining > 0:
        model.learn(
            total_timesteps=remaining,
            callback=CallbackList(callbacks),
            reset_num_timesteps=resume_path is None,
            tb_log_name="ppo",
        )
    wall = time.perf_counter() - t0
    if evaluator is not None and remaining > 0:
        evaluator.evaluate_now()
    meta["train_wall_s"] = wall
    final = save_checkpoint(model, run_dir / "final.zip", meta)
    if args.checkpoint_freq > 0:
        save_checkpoint(model, run_dir / "checkpoints" / "last.zip", meta)
    best = run_dir / "best.zip"
    return TrainResult(
        run_dir=run_dir,
        final_path=final,
        best_path=best if best.exists() else None,
        wall_s=wall,
        num_timesteps=int(model.num_timesteps),
        history=list(evaluator.history) if evaluator is not None else [],
        model=model,
    )
