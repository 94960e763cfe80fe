"""MAPPO on the formation env with BenchMARL: a custom task in about 30 lines.

BenchMARL builds its tasks from ``TaskClass`` objects. BenchMARL's own ``PettingZooClass``
already derives every spec (observation, info, state, action) from a TorchRL
``PettingZooWrapper``, so a task for any ParallelEnv only says how to make the env. The
formation env's infos are flat numbers, which is what lets TorchRL turn them into tensors.

Run (BenchMARL is not a dependency of the project; it pins its own TorchRL):

    pip install benchmarl formation-env
    python examples/benchmarl_mappo.py --frames 4000
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path
from typing import Any

from benchmarl.algorithms import MappoConfig
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.experiment import Experiment, ExperimentConfig
from benchmarl.models.mlp import MlpConfig
from torchrl.envs import PettingZooWrapper

import formation_env

__all__ = ["FormationTask", "main"]


class FormationTask(PettingZooClass):
    """The formation env as a BenchMARL task; ``config`` holds the env's keyword arguments."""

    def get_env_fun(self, num_envs: int, continuous_actions: bool, seed: Any, device: Any):
        config = dict(self.config)
        return lambda: PettingZooWrapper(
            env=formation_env.parallel_env(**config),
            return_state=True,  # the env's global state() for MAPPO's centralised critic
            use_mask=False,
            categorical_actions=False,
            seed=seed,
            device=device,
        )

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: Any) -> bool:
        return False

    @staticmethod
    def env_name() -> str:
        return "formation_env"


def main() -> None:
    """Train MAPPO for ``--frames`` environment steps (counting all agents' steps once)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=4000, help="frames to collect")
    parser.add_argument("--robots", type=int, default=4, help="number of robots")
    parser.add_argument("--out", default=None, help="BenchMARL's output folder (temp dir)")
    args = parser.parse_args()
    task = FormationTask(
        "formation", {"n_robots": args.robots, "shape": "ellipse", "max_cycles": 100}
    )
    exp = ExperimentConfig.get_from_yaml()
    exp.max_n_frames = args.frames
    exp.on_policy_collected_frames_per_batch = 1000
    exp.on_policy_n_envs_per_worker = 2
    exp.on_policy_minibatch_size = 250
    exp.on_policy_n_minibatch_iters = 4
    exp.evaluation = exp.render = False
    exp.loggers = ["csv"]
    exp.save_folder = args.out or tempfile.mkdtemp(prefix="benchmarl-")
    Path(exp.save_folder).mkdir(parents=True, exist_ok=True)  # BenchMARL makes only a subfolder
    experiment = Experiment(
        task=task,
        algorithm_config=MappoConfig.get_from_yaml(),
        model_config=MlpConfig.get_from_yaml(),
        critic_model_config=MlpConfig.get_from_yaml(),
        seed=0,
        config=exp,
    )
    experiment.run()
    print(f"done: {experiment.total_frames} frames, results in {exp.save_folder}")


if __name__ == "__main__":
    main()
