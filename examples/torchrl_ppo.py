"""Multi-agent PPO on a formation task with TorchRL's own modules: the whole recipe in one file.

The pattern is TorchRL's multi-agent PPO tutorial, on the package's PettingZoo env instead of
VMAS: TorchRL's ``PettingZooWrapper`` puts every robot in one group (``"robot"``); the policy
is a ``MultiAgentMLP`` with parameters shared by all robots, each reading its own observation,
feeding a ``TanhNormal`` through a ``ProbabilisticActor``; the critic is a ``MultiAgentMLP``
too, centralised (it reads every robot's observation: MAPPO) unless ``--no-centralised-critic``
(IPPO). A ``SyncDataCollector`` gathers the frames; TorchRL's ``GAE`` and ``ClipPPOLoss`` do all
of PPO's maths, so this file holds no loss or advantage code of its own. The reward is the
task's own (for a v2 task the reward that learns, computed by the env): no shaping is added.

Why a recipe beside BenchMARL's (``examples/benchmarl_mappo.py``): BenchMARL hides the loop
behind its configs; this one shows it, in the few dozen lines a user would adapt, and its
collector is TorchRL's plain one. It runs in the BenchMARL venv (TorchRL 0.11)::

    python examples/torchrl_ppo.py --tiny                # a few hundred frames: checks the install
    python examples/torchrl_ppo.py --task Star6-v2 --frames 120000 --out runs/torchrl_ppo

A frame is one step of one swarm (all its robots act in it), as in BenchMARL. Outputs, in
``--out``: ``progress.csv`` (one row per iteration: frames, wall seconds, the mean return of
the episodes that ended in the batch, their success, the three losses), ``policy.pt`` (the
policy's weights and the observation normaliser's statistics) and ``summary.json`` (the
arguments, the totals and the held-out evaluation: the package's harness,
:func:`formation_env.baselines.evaluate.evaluate`, on ``--eval-episodes`` seeds from
``--eval-seed``, which training never uses).
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import time
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from formation_env.baselines.policies import ArrayPolicy

__all__ = ["TINY", "Args", "TorchRLPolicy", "build", "evaluate_policy", "main", "parse_args"]

#: what ``--tiny`` sets: two iterations of 200 frames on 50-step episodes, enough to run
#: every part of the loop (collection, GAE, the loss, the evaluation), not to learn
TINY: dict[str, Any] = {
    "frames": 400,
    "frames_per_batch": 200,
    "minibatch_size": 100,
    "epochs": 2,
    "max_cycles": 50,
    "norm_steps": 50,
    "eval_episodes": 2,
}
#: the CSV's columns, in order
COLUMNS = (
    "iteration",
    "frames",
    "wall_s",
    "episodes",
    "episode_reward_mean",
    "train_success",
    "loss_objective",
    "loss_critic",
    "loss_entropy",
)


@dataclass
class Args:
    """Arguments of one run (every field is a flag: ``--frames-per-batch``)."""

    task: str = "Star6-v2"
    """task id (Star6-v2, Ellipse5-v2, ...) or its name"""
    frames: int = 120_000
    """env frames to train for (one frame: one step of one swarm)"""
    frames_per_batch: int = 2400
    """frames collected per iteration (the batch of one PPO update)"""
    epochs: int = 10
    """passes of PPO over each batch"""
    minibatch_size: int = 400
    """frames per minibatch (each holds every robot of those frames)"""
    lr: float = 3e-4
    """Adam step size"""
    gamma: float = 0.98
    """discount (0.98 = a 2.5 s horizon at dt = 0.05, the project's PPO default)"""
    lmbda: float = 0.95
    """GAE lambda"""
    clip_epsilon: float = 0.2
    """PPO clip range"""
    entropy_coef: float = 1e-4
    """entropy bonus (TorchRL's tutorial value)"""
    vf_coef: float = 0.5
    """weight of the critic's squared error in the loss"""
    max_grad_norm: float = 1.0
    """gradient clipping"""
    hidden: int = 256
    """units of each of the two hidden layers of the policy and of the critic"""
    centralised_critic: bool = True
    """critic on every robot's observation (MAPPO); --no-centralised-critic: its own (IPPO)"""
    max_cycles: int | None = None
    """episode length in steps (default: the task's)"""
    norm_steps: int = 1200
    """random-action steps that set the observation normaliser's statistics"""
    max_wall_s: float = 0.0
    """stop after the iteration that passes this many seconds (0: train all --frames)"""
    eval_episodes: int = 32
    """held-out evaluation episodes at the end (0: none)"""
    eval_seed: int = 900_000
    """first held-out seed (training never resets with these)"""
    seed: int = 0
    """seed of torch and of the env's resets"""
    threads: int = 1
    """torch and simulator (numba) threads (1: small networks, batches below the kernels'
    parallel size; spare threads spinning beside each other cost more than they give)"""
    out: str = "runs/torchrl_ppo"
    """output directory (progress.csv, policy.pt, summary.json)"""
    tiny: bool = False
    """tiny budget (the TINY settings over the others): checks the install in well under a minute"""

    def __post_init__(self) -> None:
        # here rather than in parse_args, so that Args(tiny=True) in code means the same
        if self.tiny:
            for name, value in TINY.items():
                setattr(self, name, value)


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")


def parse_args(argv: list[str] | None = None) -> Args:
    """:class:`Args` from the command line: one flag per field, ``--tiny`` applying
    :data:`TINY` over the others."""
    parser = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    for f in dataclasses.fields(Args):
        kind = str(f.type)  # the annotation's text ("int | None"): annotations are lazy here
        if kind == "bool":
            parser.add_argument(
                _flag(f.name), action=argparse.BooleanOptionalAction, default=f.default
            )
            continue
        convert = int if kind.startswith("int") else float if kind == "float" else str
        parser.add_argument(_flag(f.name), type=convert, default=f.default, dest=f.name)
    return Args(**vars(parser.parse_args(argv)))


def _check(args: Args) -> None:
    """Refuse what TorchRL would refuse later (or silently round), with the flag's name."""
    for name in ("frames", "frames_per_batch", "epochs", "minibatch_size", "hidden", "threads"):
        if getattr(args, name) < 1:
            raise ValueError(f"{_flag(name)} must be >= 1, got {getattr(args, name)}")
    if args.frames_per_batch % args.minibatch_size:
        raise ValueError("--frames-per-batch must be a multiple of --minibatch-size")


def make_env(args: Args) -> Any:
    """The task's PettingZoo env under TorchRL: one group of robots, episode returns summed,
    observations normalised (statistics from a random-action rollout, fixed afterwards)."""
    from torchrl.envs import ObservationNorm, PettingZooWrapper, RewardSum, TransformedEnv

    from formation_env.training.benchmarl_task import make_parallel_env

    overrides = {} if args.max_cycles is None else {"max_cycles": args.max_cycles}
    pz = make_parallel_env(args.task, overrides)
    base = PettingZooWrapper(
        env=pz,
        group_map={"robot": list(pz.possible_agents)},  # every robot in one group
        use_mask=False,  # every robot acts at every step until the episode ends
        categorical_actions=False,
        seed=args.seed,  # the env's reset seed: training's episodes follow from it
    )
    env = TransformedEnv(
        base,
        RewardSum(in_keys=[("robot", "reward")], out_keys=[("robot", "episode_reward")]),
    )
    norm = ObservationNorm(in_keys=[("robot", "observation")], standard_normal=True)
    env.append_transform(norm)
    # over steps and robots: one statistic per observation field, shared like the policy
    norm.init_stats(num_iter=args.norm_steps, reduce_dim=(0, 1), cat_dim=0)
    norm.scale.data.clamp_(min=1e-3)  # a field constant in the rollout must not blow up
    return env


def build(args: Args, env: Any) -> tuple[Any, Any, Any]:
    """The policy, the critic and TorchRL's PPO loss (GAE as its value estimator)."""
    import torch
    from tensordict.nn import NormalParamExtractor, TensorDictModule
    from torchrl.modules import MultiAgentMLP, ProbabilisticActor, TanhNormal
    from torchrl.objectives import ClipPPOLoss, ValueEstimators

    n_agents = len(env.group_map["robot"])
    obs_dim = env.observation_spec["robot", "observation"].shape[-1]
    action_spec = env.full_action_spec["robot", "action"]
    act_dim = action_spec.shape[-1]
    policy_net = torch.nn.Sequential(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=2 * act_dim,  # loc and scale of each action
            n_agents=n_agents,
            centralised=False,  # each robot acts on its own observation
            share_params=True,  # one policy for every robot
            depth=2,
            num_cells=args.hidden,
            activation_class=torch.nn.Tanh,
        ),
        NormalParamExtractor(),
    )
    policy = ProbabilisticActor(
        module=TensorDictModule(
            policy_net,
            in_keys=[("robot", "observation")],
            out_keys=[("robot", "loc"), ("robot", "scale")],
        ),
        spec=action_spec,
        in_keys=[("robot", "loc"), ("robot", "scale")],
        out_keys=[("robot", "action")],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": action_spec.space.low, "high": action_spec.space.high},
        return_log_prob=True,
        log_prob_key=("robot", "sample_log_prob"),
    )
    critic = TensorDictModule(
        MultiAgentMLP(
            n_agent_inputs=obs_dim,
            n_agent_outputs=1,
            n_agents=n_agents,
            centralised=args.centralised_critic,
            share_params=True,
            depth=2,
            num_cells=args.hidden,
            activation_class=torch.nn.Tanh,
        ),
        in_keys=[("robot", "observation")],
        out_keys=[("robot", "state_value")],
    )
    loss = ClipPPOLoss(
        actor_network=policy,
        critic_network=critic,
        clip_epsilon=args.clip_epsilon,
        entropy_bonus=args.entropy_coef > 0,
        entropy_coeff=args.entropy_coef,
        critic_coeff=args.vf_coef,
        loss_critic_type="l2",  # CleanRL's squared error: returns here are tens, not ones
        normalize_advantage=True,  # per minibatch, as CleanRL: the step ignores the reward scale
    )
    loss.set_keys(
        reward=("robot", "reward"),
        action=("robot", "action"),
        sample_log_prob=("robot", "sample_log_prob"),
        value=("robot", "state_value"),
        # the wrapper gives each robot its done flags: GAE reads them beside the rewards
        done=("robot", "done"),
        terminated=("robot", "terminated"),
    )
    # an episode's end is a truncation (max_cycles): GAE bootstraps from the next value there
    loss.make_value_estimator(ValueEstimators.GAE, gamma=args.gamma, lmbda=args.lmbda)
    return policy, critic, loss


class TorchRLPolicy(ArrayPolicy):
    """The trained policy in the harness's policy interface (a ``BatchPolicy``).

    ``act_batch`` normalises the ``(B, N, obs_dim)`` observations with the training run's
    fixed statistics and returns the policy's deterministic action (``tanh`` of the mean):
    what a deployed policy does, with no exploration noise. :class:`ArrayPolicy` adds the
    dict and flat packings, so the harness can run it on either of its backends.
    """

    def __init__(self, env: Any, policy: Any, loc: Any, scale: Any) -> None:
        super().__init__(env)
        self.policy, self.loc, self.scale = policy, loc, scale

    def reset_batch(self, seeds: Sequence[int | None]) -> None:
        """Nothing to clear: the policy is memoryless and deterministic."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """``(B, N, obs_dim)`` observations -> ``(B, N, 2)`` actions in [-1, 1]."""
        import torch
        from tensordict import TensorDict
        from torchrl.envs.utils import ExplorationType, set_exploration_type

        x = (torch.as_tensor(obs, dtype=torch.float32) - self.loc) / self.scale
        td = TensorDict({("robot", "observation"): x}, batch_size=[x.shape[0]])
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            return self.policy(td)["robot", "action"].numpy().astype(np.float32)


def evaluate_policy(args: Args, policy: Any, norm: Any) -> dict[str, Any]:
    """The package's harness on the held-out seeds: success rate (Wilson interval) and means."""
    from formation_env.baselines.evaluate import evaluate

    loc, scale = norm.loc.detach().clone(), norm.scale.detach().clone()
    result = evaluate(
        lambda env: TorchRLPolicy(env, policy, loc, scale),
        args.task,
        seeds=args.eval_seed,
        episodes=args.eval_episodes,
        max_cycles=args.max_cycles,
        label="torchrl_ppo",
    )
    s = result.summary
    keys = ("success_rate", "success_rate_ci_low", "success_rate_ci_high", "n_episodes")
    out = {k: s[k] for k in keys}
    for k in ("final_mean_distance", "min_pair_distance", "mean_return", "spacing_error"):
        if k in s:
            out[k] = s[k]
    out["n_episodes"] = int(out["n_episodes"])
    out.update(first_seed=args.eval_seed, backend=result.backend, wall_s=result.wall_time)
    return out


def _finished(batch: Any) -> tuple[int, float, float]:
    """Episodes that ended in ``batch``: count, mean return (over robots too), success rate."""
    done = batch["next", "robot", "done"].squeeze(-1).all(-1)  # (frames,): the swarm's end
    n = int(done.sum())
    if n == 0:
        return 0, math.nan, math.nan
    ret = batch["next", "robot", "episode_reward"][done].mean().item()
    success = batch["next", "robot", "info", "success"][done].float().mean().item()
    return n, ret, success


def train(args: Args) -> dict[str, Any]:
    """Train as ``args`` says; writes the outputs and returns the summary."""
    import numba
    import torch
    from torchrl.collectors import SyncDataCollector
    from torchrl.data.replay_buffers import ReplayBuffer
    from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
    from torchrl.data.replay_buffers.storages import LazyTensorStorage

    _check(args)
    # the advantages are normalised over the robots too, on purpose (one shared policy):
    # TorchRL's warning that they have more dimensions than the batch is about that
    warnings.filterwarnings("ignore", "You requested advantage normalization", UserWarning)
    torch.set_num_threads(args.threads)  # a pool's handoffs cost more than the 6x256 matmuls
    numba.set_num_threads(min(args.threads, numba.config.NUMBA_NUM_THREADS))
    torch.manual_seed(args.seed)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    env = make_env(args)
    policy, _critic, loss = build(args, env)
    collector = SyncDataCollector(
        env,
        policy,
        frames_per_batch=args.frames_per_batch,
        total_frames=args.frames,
        device="cpu",
    )
    buffer = ReplayBuffer(
        storage=LazyTensorStorage(args.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=args.minibatch_size,
    )
    optim = torch.optim.Adam(loss.parameters(), lr=args.lr)
    rows: list[dict[str, Any]] = []
    frames = 0
    with (out / "progress.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for i, batch in enumerate(collector):
            with torch.no_grad():  # advantages and value targets, TorchRL's GAE
                loss.value_estimator(
                    batch,
                    params=loss.critic_network_params,
                    target_params=loss.target_critic_network_params,
                )
            buffer.extend(batch.reshape(-1))
            losses: dict[str, list[float]] = {"objective": [], "critic": [], "entropy": []}
            for _ in range(args.epochs * (args.frames_per_batch // args.minibatch_size)):
                parts = loss(buffer.sample())
                total = parts["loss_objective"] + parts["loss_critic"]
                if "loss_entropy" in parts.keys():
                    total = total + parts["loss_entropy"]
                total.backward()
                torch.nn.utils.clip_grad_norm_(loss.parameters(), args.max_grad_norm)
                optim.step()
                optim.zero_grad()
                for k in losses:
                    key = f"loss_{k}"
                    losses[k].append(parts[key].item() if key in parts.keys() else 0.0)
            collector.update_policy_weights_()
            frames += batch.numel()
            n, ret, success = _finished(batch)
            row = {
                "iteration": i,
                "frames": frames,
                "wall_s": round(time.perf_counter() - t0, 2),
                "episodes": n,
                "episode_reward_mean": ret,
                "train_success": success,
                **{f"loss_{k}": float(np.mean(v)) for k, v in losses.items()},
            }
            writer.writerow(row)
            f.flush()
            rows.append(row)
            print(
                f"iter {i}: {frames} frames, {row['wall_s']:.0f} s, "
                f"return {ret:.1f} ({n} episodes), success {success:.2f}",
                flush=True,
            )
            if args.max_wall_s and time.perf_counter() - t0 > args.max_wall_s:
                break
    collector.shutdown()
    train_s = time.perf_counter() - t0
    norm = env.transform[-1]
    torch.save(
        {"policy": policy.state_dict(), "obs_loc": norm.loc, "obs_scale": norm.scale},
        out / "policy.pt",
    )
    summary: dict[str, Any] = {
        "args": dataclasses.asdict(args),
        "frames": frames,
        "iterations": len(rows),
        "train_wall_s": round(train_s, 1),
    }
    if args.eval_episodes > 0:
        summary["eval"] = evaluate_policy(args, policy, norm)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
    return summary


def main(argv: list[str] | None = None) -> None:
    """Parse the flags, train, evaluate, and say where the results are."""
    args = parse_args(argv)
    summary = train(args)
    line = f"done: {summary['frames']} frames in {summary['train_wall_s']} s"
    if "eval" in summary:
        e = summary["eval"]
        line += f"; held-out success {e['success_rate']:.2f} on {e['n_episodes']} seeds"
    print(f"{line}; results in {args.out}")


if __name__ == "__main__":
    main()
