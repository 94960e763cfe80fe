"""A Robotarium experiment from a task and a policy: ``main.py``, the portable law, the data.

Why here and not in the library: the controller's parameters for a task come from
:func:`formation_env.baselines.analytic.controller_params_for`, the derivation the
reference policy uses, so the exported law is the evaluated one.

What is written into the output folder:

``main.py``
    the experiment on the ``rps`` API: ``Robotarium(number_of_robots=...,
    show_figure=..., initial_conditions=...)``, then ``get_poses`` → the portable
    controller → rps's unicycle barrier certificate with boundary → the wheel limit →
    ``set_velocities`` → ``step``, and ``call_at_scripts_end`` at the end. It needs only
    numpy, scipy and rps (as the Robotarium offers). ``python main.py --headless --log
    FILE`` runs it without a figure or real-time pacing and saves the poses, commands
    and rps's error counts (what ``--check`` reads).
``portable.py``
    :mod:`formation_env.robotarium.portable`, copied byte for byte.
``experiment.npz``
    the shape's arrays (EFD, Chebyshev IP, coarse samples, arc table), the start poses
    and a JSON header with the controller's parameters and the run's length.
``README.txt``
    what the experiment is and how it was made.

:func:`check_experiment` runs ``main.py`` in a subprocess with the rps simulator and
judges the logged trajectory with the library's success criterion.
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from formation_env._atomic import atomic_path
from formation_env.config import TaskConfig
from formation_env.robotarium import ROBOTARIUM, RobotariumProfile, initial_poses
from formation_env.robotarium import portable as portable_module
from formation_env.robotarium.profile import controller_overrides, robotarium_task_config

__all__ = [
    "EXPORTABLE_POLICIES",
    "EXPERIMENT_FILES",
    "MAIN_PY",
    "bundle_arrays",
    "portable_params",
    "export_experiment",
    "check_experiment",
    "judge_log",
    "require_rps",
]

#: policy spec -> phase-1 law of the exported analytic controller
EXPORTABLE_POLICIES: dict[str, str] = {
    "reference": "robust",
    "robust": "robust",
    "auto": "robust",
    "paper": "paper",
    "analytic": "paper",
}
#: the files an export writes, in the order they are written (main.py last)
EXPERIMENT_FILES: tuple[str, ...] = ("portable.py", "experiment.npz", "README.txt", "main.py")

#: samples of the coarse pass of the closest-point search (formation_env.shapes.shape)
_COARSE_SAMPLES = 256


def _refuse_policy(spec: str) -> str:
    """The phase-1 law for an exportable spec, or a one-line ValueError naming why not."""
    text = spec.strip() if isinstance(spec, str) else ""
    if text in EXPORTABLE_POLICIES:
        return EXPORTABLE_POLICIES[text]
    if text.startswith("ppo:") or text.startswith("rllib:"):
        raise ValueError(
            f"policy {spec!r} cannot be exported: only the analytic controller has a portable "
            "numpy implementation (a trained network would need its weights and observation "
            "encoding ported to numpy, which is not done, and was trained at the library's "
            "scale, not the Robotarium's)"
        )
    if text in ("random", "zero"):
        raise ValueError(f"policy {spec!r} is a floor, not a controller; export reference or paper")
    raise ValueError(f"unknown policy {spec!r}; the Robotarium export takes reference or paper")


def portable_params(config: TaskConfig, mode: str = "robust") -> dict[str, Any]:
    """The portable controller's parameters for ``config``: the reference policy's
    :class:`~formation_env.control.ControllerParams` (derived from the task as
    :class:`~formation_env.baselines.analytic.AnalyticPolicy` does) and the task's sensing,
    ring and clock."""
    from formation_env.baselines.analytic import controller_params_for
    from formation_env.task.spacing import desired_gap

    params = controller_params_for(config, mode, **controller_overrides(config))
    out: dict[str, Any] = dataclasses.asdict(params)
    shape = config.shape
    want = 0.0
    if config.spacing is not None:
        want = float(desired_gap(config.spacing, config.d_des, shape.perimeter, config.n_robots)[0])
    out.update(
        dt=float(config.dt),
        sensing_radius=float(config.sensing_radius),
        task_spacing=config.spacing,
        desired_gap=want,
        ring_clip=3.0 * float(config.arena_half_size),  # the env's "far" observation bound
    )
    return out


def bundle_arrays(shape: Any) -> dict[str, np.ndarray]:
    """The arrays of :class:`formation_env.robotarium.portable.PortableShape` from a library
    shape (the same coefficients, tables and samples the library evaluates)."""
    ip = shape.implicit
    table = shape.arc_table
    coarse = shape.efd(np.arange(_COARSE_SAMPLES) * (2.0 * np.pi / _COARSE_SAMPLES))
    return {
        "a0": np.float64(shape.a0),
        "c0": np.float64(shape.c0),
        "coeffs": np.asarray(shape.coeffs, dtype=np.float64),
        "coarse": np.asarray(coarse, dtype=np.float64),
        "ip_center": np.asarray(ip.center, dtype=np.float64),
        "ip_scale": np.float64(ip.scale),
        "ip_cheb": np.asarray(ip.cheb_coeffs, dtype=np.float64),
        "perimeter": np.float64(shape.perimeter),
        "center": np.asarray(shape.center, dtype=np.float64),
        "arc_s": np.asarray(table.s, dtype=np.float64),
        "arc_speed": np.asarray(table.speed, dtype=np.float64),
        "arc_step": np.float64(table.step),
        "arc_perimeter": np.float64(table.perimeter),
    }


MAIN_PY = '''"""Robotarium experiment: {task}, {n} robots, policy {policy}.

Exported by formation_env {version}. Shape formation (Esin & Unel): the robots reach
the curve along its implicit polynomial, then spread along it. The control law is
portable.py; its data is experiment.npz.
Run as the Robotarium does (python main.py), or headless:
    python main.py --headless --log run.npz
"""

import argparse
import json
import os

import numpy as np
import rps.robotarium as robotarium
from rps.utilities.barrier_certificates import create_unicycle_barrier_certificate_with_boundary

from portable import PortableController, limit_wheels, load_bundle

HERE = os.path.dirname(os.path.abspath(__file__))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--headless", action="store_true", help="no figure, no real-time pacing")
    parser.add_argument("--log", default=None, help="save poses, commands and errors (.npz)")
    parser.add_argument("--iterations", type=int, default=None, help="run this many steps")
    args = parser.parse_args(argv)

    shape, params, meta = load_bundle(os.path.join(HERE, "experiment.npz"))
    with np.load(os.path.join(HERE, "experiment.npz"), allow_pickle=False) as data:
        x0 = np.array(data["initial_conditions"], dtype=np.float64)
    n = int(meta["n_robots"])
    iterations = int(meta["iterations"] if args.iterations is None else args.iterations)
    r = robotarium.Robotarium(
        number_of_robots=n,
        show_figure=not args.headless,
        sim_in_real_time=not args.headless,
        initial_conditions=x0.copy(),
    )
    x_min, y_min, width, height = meta["boundaries"]
    barrier = create_unicycle_barrier_certificate_with_boundary(
        barrier_gain=float(meta["barrier_gain"]),
        safety_radius=float(meta["barrier_safety_radius"]),
        boundary_points=np.array([x_min, x_min + width, y_min, y_min + height]),
    )
    controller = PortableController(shape, params)
    poses, commands = [], []
    for _ in range(iterations):
        x = r.get_poses()
        dxu = controller.step(x.T.copy()).T  # (2, N): the formation law
        dxu = barrier(dxu, x)  # rps's collision and boundary certificate
        # the wheel limit, 1 % inside rps's, so that round-off never counts as an error
        dxu = limit_wheels(dxu, 0.99 * meta["max_wheel_velocity"], meta["wheel_radius"],
                           meta["base_length"])
        if args.log:
            poses.append(x.copy())
            commands.append(dxu.copy())
        r.set_velocities(np.arange(n), dxu)
        r.step()
    if args.log:
        errors = {{k: int(v) for k, v in r._errors.items() if not k.endswith("_string")}}
        np.savez(args.log, poses=np.array(poses), commands=np.array(commands),
                 errors_json=np.array(json.dumps(errors)))
    r.call_at_scripts_end()


if __name__ == "__main__":
    main()
'''

README = """Robotarium experiment exported by formation-env {version}

task       {task} under the Robotarium profile (shape scaled to {size:.3f} m half-size)
robots     {n}
policy     {policy} (the analytic controller, phase-1 law {mode})
seed       {seed} (start poses)
length     {iterations} iterations of {dt} s ({seconds:.1f} s)

Files: main.py (the experiment, rps API), portable.py (the control law, numpy only),
experiment.npz (shape, start poses, parameters). Needs numpy, scipy and rps.
Headless check: python main.py --headless --log run.npz
"""


def export_experiment(
    task: str,
    policy: str,
    n_robots: int | None,
    out: str | os.PathLike[str],
    seed: int = 0,
    profile: RobotariumProfile = ROBOTARIUM,
) -> tuple[Path, TaskConfig]:
    """Write the Robotarium experiment for ``task`` and ``policy`` into ``out``.

    Every file is written atomically (a reader sees the old file or the new, never half of
    one), ``main.py`` last: an export that fails leaves no ``main.py`` in a new folder, and
    an earlier export's ``main.py`` (which reads whichever data lies beside it) otherwise.

    Returns:
        ``(out, config)``: the folder and the task config under the profile.

    Raises:
        ValueError: an unknown task or one the profile refuses, a policy that cannot be
            exported (one line saying why), a bad swarm size.
    """
    import formation_env

    mode = _refuse_policy(policy)
    config = robotarium_task_config(task, n_robots, profile)
    params = portable_params(config, mode)
    x0 = initial_poses(config, seed, profile)
    iterations = int(config.max_cycles)
    meta = {
        "task": task,
        "policy": policy.strip(),
        "seed": int(seed),
        "n_robots": config.n_robots,
        "iterations": iterations,
        "boundaries": list(profile.boundaries),
        "max_wheel_velocity": profile.max_wheel_velocity,
        "wheel_radius": profile.wheel_radius,
        "base_length": profile.base_length,
        "robot_diameter": profile.robot_diameter,
        "barrier_gain": profile.barrier_gain,
        "barrier_safety_radius": profile.barrier_safety_radius,
    }
    header = json.dumps({"params": params, "meta": meta}, sort_keys=True)
    arrays = bundle_arrays(config.shape)
    arrays["initial_conditions"] = x0
    arrays["header_json"] = np.array(header)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    version = formation_env.__version__
    fmt = {"task": task, "n": config.n_robots, "policy": policy.strip(), "version": version}
    size = 0.5 * float(np.max(np.ptp(config.shape.sample(4096), axis=0)))
    texts = {
        "portable.py": Path(portable_module.__file__).read_bytes(),
        "README.txt": README.format(
            **fmt,
            mode=mode,
            seed=seed,
            iterations=iterations,
            dt=config.dt,
            seconds=iterations * config.dt,
            size=size,
        ).encode(),
        "main.py": MAIN_PY.format(**fmt).encode(),
    }
    for name in EXPERIMENT_FILES:
        with atomic_path(folder / name) as tmp:
            if name == "experiment.npz":
                with open(tmp, "wb") as fh:
                    np.savez(fh, **arrays)
            else:
                tmp.write_bytes(texts[name])
    return folder, config


def judge_log(config: TaskConfig, log: dict[str, Any]) -> dict[str, Any]:
    """rps's violation counts and the library's verdict on a logged run.

    Returns:
        A dict: ``iterations``, ``seconds``, ``collisions``, ``boundary``, ``actuator``
        (rps's counts), ``min_pair_distance`` (metres), ``formed_final`` (formed at the
        last sample), ``formed_seconds`` (how long it had held at the end), ``success``
        (the task's success criterion: formed over its window, no pair closer than its
        minimum), ``first_formed_seconds`` (start of the final formed run, or None).
    """
    from formation_env.task.spacing import desired_gap, gap_error, ring
    from formation_env.task.success import formed, success_criterion, trailing_run

    poses = np.asarray(log["poses"], dtype=np.float64)  # (T, 3, N)
    errors = log["errors"]
    shape = config.shape
    T, _, n = poses.shape
    pos = np.transpose(poses[:, :2, :], (0, 2, 1))  # (T, N, 2)
    theta, dist = shape.closest(pos)  # (T, N)
    crit = success_criterion(config)
    if config.spacing is not None:
        want = desired_gap(config.spacing, config.d_des, shape.perimeter, n)
        r = ring(shape.arc_length(theta), np.full(T, shape.perimeter))
        err = gap_error(r, config.spacing, np.full(T, want[0]))
        trace = formed(crit, dist, err, np.full(T, want[0]))
    else:
        trace = formed(crit, dist)
    run = int(trailing_run(trace[None])[0])
    diff = pos[:, :, None, :] - pos[:, None, :, :]
    d = np.sqrt(np.sum(diff * diff, axis=-1)) + np.eye(n)[None] * 1e9
    min_pair = float(d.min()) if n > 1 else float("inf")
    ok = bool(run >= crit.window and min_pair >= crit.min_pair)
    return {
        "iterations": int(T),
        "seconds": T * config.dt,
        "collisions": int(errors.get("collision", 0)),
        "boundary": int(errors.get("boundary", 0)),
        "actuator": int(errors.get("actuator", 0)),
        "min_pair_distance": min_pair,
        "formed_final": bool(trace[-1]),
        "formed_seconds": run * config.dt,
        "first_formed_seconds": (T - run) * config.dt if run > 0 else None,
        "success": ok,
    }


def require_rps() -> None:
    """Refuse, before any work, a check where rps or cvxopt cannot be imported.

    Raises:
        ImportError: one of them is missing (the message names the extra to install).
    """
    import importlib.util

    for module, package in (("rps", "robotarium-python-simulator"), ("cvxopt", "cvxopt")):
        if importlib.util.find_spec(module) is None:
            raise ImportError(
                f'--check needs the rps simulator: pip install -e ".[robotarium]" ({package})'
            )


def check_experiment(
    folder: str | os.PathLike[str],
    config: TaskConfig,
    timeout: float = 1800.0,
    iterations: int | None = None,
) -> dict[str, Any]:
    """Run ``folder/main.py`` headless in the rps simulator (a subprocess) and judge it.

    ``iterations`` shortens the run (tests); by default main.py runs the task's length.

    Raises:
        ImportError: rps (or cvxopt) is not importable.
        RuntimeError: main.py failed (its last stderr line is in the message).
    """
    require_rps()
    folder = Path(folder)
    env = dict(os.environ, MPLBACKEND="Agg")
    with tempfile.TemporaryDirectory() as tmp:
        log_path = Path(tmp) / "run.npz"
        command = [sys.executable, "main.py", "--headless", "--log", str(log_path)]
        if iterations is not None:
            command += ["--iterations", str(int(iterations))]
        proc = subprocess.run(
            command,
            cwd=folder, env=env, capture_output=True, text=True, timeout=timeout,
        )  # fmt: skip
        if proc.returncode != 0:
            tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
            raise RuntimeError(f"main.py exited with {proc.returncode}: {tail}")
        with np.load(log_path, allow_pickle=False) as data:
            log = {
                "poses": data["poses"],
                "errors": json.loads(str(data["errors_json"])),
            }
    report = judge_log(config, log)
    report["rps_output"] = proc.stdout.strip()
    return report
