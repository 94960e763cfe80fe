"""The BenchMARL route: the recipe ``examples/benchmarl_mappo.py`` trains MAPPO and IPPO, and
its task is the package's PettingZoo env.

Why a test: BenchMARL pins its own TorchRL, so nothing else in the suite runs it; this is
what keeps the README's BenchMARL commands working. Marked ``benchmarl`` and deselected by
default: run it in the BenchMARL venv (``pip install -e ".[benchmarl]" pytest``) with
``python -m pytest -q -m benchmarl tests/test_benchmarl.py``; without BenchMARL it skips.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from types import ModuleType

os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

pytest.importorskip("benchmarl")
np = pytest.importorskip("numpy")
torch = pytest.importorskip("torch")
numba = pytest.importorskip("numba")

from torchrl.envs.utils import step_mdp  # noqa: E402

from formation_env import formation_v1, formation_v2  # noqa: E402
from formation_env.training.benchmarl_task import DEFAULT_TASK, FormationTask  # noqa: E402
from tests.example_scripts import load_example  # noqa: E402

pytestmark = [
    pytest.mark.benchmarl,
    pytest.mark.filterwarnings("ignore:PettingZoo in TorchRL is tested:UserWarning"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning"),
]

ROOT = Path(__file__).resolve().parents[1]
RECIPE = ROOT / "examples" / "benchmarl_mappo.py"


def _recipe() -> ModuleType:
    """The example script as a module."""
    return load_example("benchmarl_mappo")


def _new_paths_in_checkout() -> set[str] | None:
    """Untracked and ignored paths of the checkout, without bytecode and numba caches.

    None outside a git checkout (an unpacked sdist), where the check is skipped.
    """
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        return None
    out = subprocess.run(
        ["git", "status", "--porcelain", "--ignored"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    return {
        line[3:]
        for line in out.splitlines()
        if line[:2] in ("??", "!!") and "__pycache__" not in line
    }


def _scalar(run: Path, name: str) -> list[float]:
    """The values of one of BenchMARL's CSV scalars (rows ``step,value``)."""
    path = run / "scalars" / f"{name}.csv"
    with path.open(newline="") as f:
        return [float(row[1]) for row in csv.reader(f)]


@pytest.mark.slow
@pytest.mark.parametrize("algorithm", ["mappo", "ippo"])
def test_the_tiny_run_trains_and_writes_only_into_its_folder(algorithm, tmp_path, monkeypatch):
    recipe = _recipe()
    monkeypatch.chdir(tmp_path)  # anything written relative to the working directory lands here
    before = _new_paths_in_checkout()
    out = tmp_path / "out"
    args = recipe.parse_args(["--tiny", "--algorithm", algorithm, "--out", str(out)])
    assert args.frames == recipe.TINY["frames"] and args.task == DEFAULT_TASK == "Star6-v2"

    threads = torch.get_num_threads(), numba.get_num_threads()
    try:
        experiment = recipe.run(args)
    finally:
        torch.set_num_threads(threads[0])  # the recipe sets both for the process
        numba.set_num_threads(threads[1])

    assert experiment.total_frames == args.frames
    assert experiment.n_iters_performed == args.frames // args.frames_per_batch
    folder = Path(experiment.folder_name)
    assert folder.parent == out
    assert (folder / "checkpoints" / f"checkpoint_{args.frames}.pt").is_file()
    assert (folder / "config.pkl").is_file()
    scalars = folder / folder.name
    for loss in ("loss_objective", "loss_critic", "loss_entropy"):
        values = _scalar(scalars, f"train_robot_{loss}")
        assert len(values) == experiment.n_iters_performed, loss
        assert all(math.isfinite(v) for v in values), (loss, values)
    assert _scalar(scalars, "counters_total_frames")[-1] == args.frames
    rewards = _scalar(scalars, "collection_reward_reward_mean")
    assert rewards and all(math.isfinite(v) for v in rewards)
    # the evaluation ran whole episodes of the task's length (FormationTask.max_steps)
    assert _scalar(scalars, "eval_reward_episode_len_mean")[-1] == args.max_cycles
    assert _scalar(scalars, "collection_robot_info_success")  # the env's infos are logged
    # the harness's evaluation of the trained policy on the held-out seeds
    heldout = json.loads((folder / "heldout.json").read_text())
    assert heldout == experiment.heldout
    assert heldout["n_episodes"] == args.heldout_episodes
    assert heldout["first_seed"] == args.heldout_seed and heldout["task"] == args.task
    assert 0.0 <= heldout["success_rate"] <= 1.0 and heldout["backend"] == "batch"
    # BenchMARL requires torchvision, whose PyPI wheels do not load beside the CPU torch;
    # an MLP run must not import it
    assert "torchvision" not in sys.modules
    assert _new_paths_in_checkout() == before


@pytest.mark.parametrize(
    ("task_id", "module", "kwargs"),
    [
        ("Star6-v2", formation_v2, {"shape": "star", "n_robots": 6, "spacing": "even"}),
        ("Star6-v1", formation_v1, {"shape": "star", "n_robots": 6}),
        ("Ellipse5-v1", formation_v1, {"shape": "ellipse", "n_robots": 5}),
    ],
)
def test_the_task_is_the_pettingzoo_env(task_id, module, kwargs):
    """Same seed, same actions: the TorchRL env BenchMARL steps and the PettingZoo env of
    the task's version (built from the documented parameters, not through the registry) give
    the same observations, state and rewards (v2: the learning reward's terms) up to float32,
    and truncate at the same step."""
    seed, max_cycles = 7, 12
    task = FormationTask(task_id, {"max_cycles": max_cycles})
    env = task.get_env_fun(num_envs=1, continuous_actions=True, seed=seed, device="cpu")()
    assert task.max_steps(env) == max_cycles
    agents = task.group_map(env)["robot"]
    ref = module.parallel_env(dynamics="unicycle", max_cycles=max_cycles, **kwargs)
    assert agents == ref.possible_agents

    td = env.reset(seed=seed)
    obs, _ = ref.reset(seed=seed)
    np.testing.assert_array_equal(
        td["robot", "observation"].numpy(), np.stack([obs[a] for a in agents])
    )
    rng = np.random.default_rng(0)
    for t in range(max_cycles):
        actions = rng.uniform(-1.0, 1.0, size=(len(agents), 2)).astype(np.float32)
        td["robot", "action"] = torch.as_tensor(actions)
        nxt = env.step(td)["next"]
        obs, rewards, _, truncations, infos = ref.step(dict(zip(agents, actions)))
        np.testing.assert_array_equal(
            nxt["robot", "observation"].numpy(), np.stack([obs[a] for a in agents])
        )
        np.testing.assert_array_equal(nxt["state"].numpy(), ref.state())
        np.testing.assert_allclose(
            nxt["robot", "reward"].numpy()[:, 0],
            np.array([rewards[a] for a in agents], dtype=np.float32),
            rtol=1e-6,
            atol=1e-6,
        )
        np.testing.assert_array_equal(
            nxt["robot", "info", "success"].numpy(),
            np.array([infos[a]["success"] for a in agents], dtype=np.float32),
        )
        assert bool(nxt["done"]) == (t == max_cycles - 1) == all(truncations.values())
        td = step_mdp(td.set("next", nxt))


def test_the_episode_length_is_the_envs_own():
    """A task that names no ``max_cycles`` (the v2 ids) runs the length its env derives;
    BenchMARL's rollouts and evaluations must stop there, not at a constant of their own."""
    ref = formation_v2.parallel_env(shape="star", n_robots=6, spacing="even")
    assert FormationTask("Star6-v2").max_steps(None) == ref.config.max_cycles
    assert FormationTask("Star6-v1").max_steps(None) == 1200  # v1 pins its length


def test_the_flags_and_their_checks():
    recipe = _recipe()
    tiny = recipe.parse_args(["--tiny", "--task", "Ellipse5-v1"])
    assert tiny.task == "Ellipse5-v1" and tiny.tiny  # any task stays choosable
    assert FormationTask().name == DEFAULT_TASK == recipe.Args().task
    assert {k: getattr(tiny, k) for k in recipe.TINY} == recipe.TINY
    assert recipe.Args(tiny=True) == recipe.parse_args(["--tiny"])
    assert recipe.parse_args(["--max-cycles", "30"]).max_cycles == 30
    assert recipe.parse_args([]) == recipe.Args()
    for bad in (
        {"algorithm": "qmix"},
        {"frames_per_batch": 7, "n_envs": 2},
        {"eval_interval": 100, "frames_per_batch": 60},
        {"threads": 0},
    ):
        with pytest.raises(ValueError):
            recipe.build_experiment(dataclasses.replace(recipe.Args(), **bad))
    with pytest.raises(Exception, match="(?i)task"):
        FormationTask("NoSuchTask-v9")
