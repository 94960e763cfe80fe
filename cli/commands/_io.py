"""Plumbing shared by every ``formation-env`` subcommand: errors, output folders, atomic results.

Why one module: each subcommand must fail the same way (one line on stderr, exit code 2,
no traceback; Ctrl-C one line and exit code 130), refuse an unwritable ``--out`` before any
work, and leave a result set either complete or absent. Written once here, the rules
cannot drift apart between subcommands.

Output folders: ``--out`` governs every file a subcommand writes. Without it, a subcommand
writes into a fresh ``runs/<command>-<time>/`` under the current directory (``runs/`` is
ignored by git), so that running a documented command in the checkout leaves ``git
status`` clean and never replaces an earlier run. An ``--out`` that already holds an
earlier run's results is refused unless ``--force`` is given. Regenerating the
repository's own ``docs/`` is an explicit step, ``--docs`` (see :func:`resolve_out`).
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn

from formation_env._atomic import atomic_path, deferred_interrupt

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERRUPTED",
    "CommandError",
    "OneLineArgumentParser",
    "run_guarded",
    "error_line",
    "check_writable",
    "source_checkout",
    "default_out",
    "docs_folder",
    "resolve_out",
    "refuse_overwrite",
    "add_output_arguments",
    "ResultSet",
    "atomic_path",
    "deferred_interrupt",
    "require_positive",
    "require_finite",
    "require_names",
    "physical_memory",
    "require_memory",
    "preflight_policies",
    "add_ray_arguments",
    "TRAIN_HINT",
]

#: exit code of bad input (argparse's own convention)
EXIT_BAD_INPUT = 2
#: exit code after Ctrl-C (128 + SIGINT, the shell's convention)
EXIT_INTERRUPTED = 130
#: what to install when stable-baselines3 / torch are missing
TRAIN_HINT = 'pip install -e ".[train]" in the repository checkout'


class CommandError(ValueError):
    """Bad input of a subcommand, reported as one line on stderr with exit code 2."""


class OneLineArgumentParser(argparse.ArgumentParser):
    """An argparse parser whose usage errors are one line (``prog: error: msg``), exit 2.

    argparse prints the whole usage block before the message; the project's rule is one
    line per error, so the usage is left to ``--help``.
    """

    def error(self, message: str) -> NoReturn:
        """Print ``prog: error: message (see --help)`` and exit with code 2."""
        self.exit(EXIT_BAD_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def error_line(prog: str, exc: BaseException) -> str:
    """One line for ``exc``: ``prog: error: message``, without a doubled "Error:" prefix.

    A multi-line message is joined with "; " (the rule is one line per error).
    """
    text = str(exc).strip()
    if isinstance(exc, KeyError) and text.startswith(("'", '"')):
        text = text[1:-1]
    if isinstance(exc, OSError) and exc.filename is not None and exc.strerror:
        text = f"{exc.filename}: {exc.strerror}"
    text = re.sub(r"^(error|Error|ERROR)\s*:\s*", "", text)
    text = "; ".join(part.strip() for part in text.splitlines() if part.strip())
    return f"{prog}: error: {text or type(exc).__name__}"


def run_guarded(
    func: Callable[[argparse.Namespace], int | None], args: argparse.Namespace, prog: str
) -> int:
    """Run a subcommand: bad input -> one line, exit 2; Ctrl-C -> one line, exit 130.

    Bad input is what the project's code signals with ``ValueError`` (the library's rule),
    a missing file or folder (``OSError``), or a missing optional extra (``ImportError``,
    whose message carries the install hint). Anything else is a defect and keeps its
    traceback.
    """
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (completed result files are intact)", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (ValueError, OSError, ImportError, MemoryError) as exc:
        print(error_line(prog, exc), file=sys.stderr)
        return EXIT_BAD_INPUT


# ----------------------------------------------------------------------- validation
def require_positive(
    option: str, value: float, *, integer: bool = False, allow_zero: bool = False
) -> None:
    """Refuse a value that is not a finite number > 0 (or >= 0 with ``allow_zero``)."""
    bound = ">= 0" if allow_zero else "> 0"
    ok = value is not None and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if integer and ok:
        ok = float(value).is_integer()
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise CommandError(f"{option} must be {kind} {bound}, got {value!r}")


def require_finite(option: str, value: float) -> None:
    """Refuse NaN and infinities."""
    if value is None or not math.isfinite(value):
        raise CommandError(f"{option} must be a finite number, got {value!r}")


def require_names(option: str, values: list[str] | None) -> list[str]:
    """Split repeated and comma-separated names, keeping order, dropping exact repeats.

    Why refuse an empty name: ``--task ""`` or ``--policy ,`` would otherwise leave the
    list empty, and the command would quietly run its default instead of what was asked.

    Returns:
        The names (an empty list when the option was not given).

    Raises:
        CommandError: a value holds an empty name (``""``, ``","``, ``"a,,b"``).
    """
    out: list[str] = []
    for v in values or []:
        for part in v.split(","):
            part = part.strip()
            if not part:
                raise CommandError(f"{option} {v!r} holds an empty name")
            if part not in out:
                out.append(part)
    return out


def physical_memory() -> int | None:
    """Bytes of memory of this machine, or ``None`` where the OS does not say."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, ValueError, OSError):
        return None


def require_memory(need: int, what: str, advice: str) -> None:
    """Refuse, before any work, a run that would hold more than half of this machine's memory.

    Why: an array sized by a huge flag fails late (after minutes of work) with a bare
    ``MemoryError``, or not at all while the machine swaps; the numbers are known up front.

    Args:
        need: bytes the run would hold.
        what: what holds them, with the flags and numbers that size it.
        advice: which flag to lower.

    Raises:
        CommandError: ``need`` is more than half the machine's memory (8 GiB where unknown).
    """
    have = physical_memory()
    budget = have // 2 if have else 8 * 2**30
    if need > budget:
        raise CommandError(
            f"{what} would hold {need / 2**30:.3g} GiB, more than half of this machine's "
            f"{budget * 2 / 2**30:.3g} GiB: {advice}"
        )


# ----------------------------------------------------------------------- output folders
def check_writable(path: str | os.PathLike[str], option: str = "--out") -> Path:
    """Refuse, before any work, an output folder that cannot be created or written.

    The folder itself is not created (a run that then fails its validation leaves nothing
    behind): the nearest existing ancestor must be a folder in which a file can be
    created. A real probe file is used rather than ``os.access``, which says yes to root
    on a read-only mount.

    Returns:
        The path as a :class:`~pathlib.Path`.

    Raises:
        CommandError: the path is a file, lies under a file, or its folder is not writable.
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise CommandError(f"{option} {os.fspath(p)!r} is a file, not a folder")
    probe = p
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        raise CommandError(
            f"{option} {os.fspath(p)!r} cannot be created: {os.fspath(probe)!r} is a file"
        )
    try:
        with tempfile.TemporaryFile(dir=probe):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise CommandError(
            f"{option} {os.fspath(p)!r} is not writable ({os.fspath(probe)!r}: {reason})"
        ) from None
    return p


def _project_name(pyproject: Path) -> str | None:
    try:
        text = pyproject.read_text(encoding="utf-8")
    except OSError:
        return None
    try:
        import tomllib
    except ImportError:  # Python 3.10: the one line that matters, by pattern
        m = re.search(r'^\s*name\s*=\s*"([^"]+)"', text, flags=re.MULTILINE)
        return m.group(1) if m else None
    try:
        return tomllib.loads(text).get("project", {}).get("name")
    except tomllib.TOMLDecodeError:
        return None


def source_checkout(cwd: str | os.PathLike[str] | None = None) -> Path | None:
    """The project's source checkout, when the command runs inside it; else ``None``.

    A checkout is the nearest ancestor of ``cwd`` (itself included) with a
    ``pyproject.toml`` whose ``project.name`` is ``formation-env`` beside a
    ``formation_env/`` folder, and only when the running ``formation_env`` package is
    that folder (an editable install or ``PYTHONPATH``). A wheel installed elsewhere never
    counts, so a user standing in a clone with a different installed version does not
    overwrite the clone's docs.
    """
    import formation_env

    running = Path(formation_env.__file__).resolve().parent
    here = Path.cwd() if cwd is None else Path(cwd)
    for folder in (here.resolve(), *here.resolve().parents):
        pyproject = folder / "pyproject.toml"
        if pyproject.is_file() and (folder / "formation_env").is_dir():
            if _project_name(pyproject) != "formation-env":
                return None
            return folder if (folder / "formation_env").resolve() == running else None
    return None


def default_out(command: str, docs_subdir: str | None = None) -> tuple[Path, bool]:
    """A fresh output folder of ``command``: ``runs/<command>-<time>[-k]``, never an old one.

    Args:
        command: the subcommand name.
        docs_subdir: ignored (the checkout's docs are written only with ``--docs``, see
            :func:`resolve_out`); kept so that older callers still work.

    Returns:
        ``(folder, False)``: the folder does not exist yet (a ``-2``, ``-3`` ... suffix is
        added when two runs start in the same second).
    """
    del docs_subdir
    base = Path("runs") / f"{command}-{time.strftime('%Y%m%d-%H%M%S')}"
    out, k = base, 2
    while out.exists():
        out = base.with_name(f"{base.name}-{k}")
        k += 1
    return out, False


def docs_folder(subdir: str | None = "figures") -> Path:
    """The checkout's ``docs/<subdir>`` (for ``--docs``).

    Raises:
        CommandError: the command does not run inside the project's source checkout with
            the package installed from it (a wheel never writes into a clone's docs).
    """
    root = source_checkout()
    if root is None:
        raise CommandError(
            "--docs regenerates the docs/ of the project's source checkout: run it from "
            "inside a checkout whose package is installed (pip install -e .), or use --out"
        )
    return root / "docs" / subdir if subdir else root / "docs"


def refuse_overwrite(
    out: str | os.PathLike[str], names: list[str], force: bool, option: str = "--out"
) -> None:
    """Refuse an output folder that already holds one of ``names`` (an earlier run's results).

    Why: a rerun into the same folder would replace the earlier results without a word;
    ``--force`` says that is meant.

    Raises:
        CommandError: one of ``names`` exists under ``out`` and ``force`` is false.
    """
    if force:
        return
    folder = Path(out)
    found = [n for n in names if (folder / n).exists()]
    if found:
        raise CommandError(
            f"{option} {os.fspath(folder)!r} already holds an earlier run ({found[0]}): give "
            "another --out, or add --force to replace it"
        )


def resolve_out(
    command: str,
    args: argparse.Namespace,
    names: list[str],
    docs_subdir: str | None = "figures",
) -> tuple[Path, bool]:
    """The output folder of a run from ``--out``, ``--docs`` and ``--force``.

    Args:
        command: the subcommand name (for the default ``runs/<command>-<time>``).
        args: the parsed flags (``out``, and ``docs`` / ``force`` where the command has them).
        names: the result files that mark an earlier run in the folder.
        docs_subdir: the folder under the checkout's ``docs/`` that ``--docs`` writes.

    Returns:
        ``(folder, is_docs)``; the folder is checked to be writable.

    Raises:
        CommandError: ``--docs`` with ``--out``, ``--docs`` outside the checkout, an
            unwritable folder, or an earlier run in ``--out`` without ``--force``.
    """
    docs = bool(getattr(args, "docs", False))
    if docs:
        if args.out is not None:
            raise CommandError("--docs writes the checkout's docs/: drop --out (or --docs)")
        out = docs_folder(docs_subdir)
    elif args.out is None:
        out = default_out(command)[0]
    else:
        out = Path(args.out)
        refuse_overwrite(out, names, bool(getattr(args, "force", False)))
    check_writable(out)
    return out, docs


def add_output_arguments(
    parser: argparse.ArgumentParser, what: str, docs: str | None = "docs/figures"
) -> None:
    """``--out``, ``--force`` and (where the command regenerates a page of the docs) ``--docs``."""
    parser.add_argument(
        "--out",
        default=None,
        metavar="DIR",
        help=f"folder of {what} (default: a new runs/COMMAND-TIME folder)",
    )
    parser.add_argument(
        "--force",
        action="store_true",
        help="replace the results of an earlier run in --out (without it, such a folder is "
        "refused)",
    )
    if docs is not None:
        parser.add_argument(
            "--docs",
            action="store_true",
            help=f"regenerate the repository's own {docs} (in the source checkout only; "
            "the files are tracked by git)",
        )


class ResultSet:
    """The files of one run, staged in a hidden folder inside ``out`` and moved in together.

    Why: a run writes several files (JSON, CSV, figures). Written in place, an interrupted
    rerun leaves new files beside the previous run's. Staged, the previous set stays
    untouched until :meth:`commit`, which renames every file with Ctrl-C held back, so
    ``out`` holds one complete set: the old or the new.

    Use::

        with ResultSet(out) as rs:
            write_json(..., rs.path("eval_results.json"))
            rs.commit()

    Leaving the block without :meth:`commit` (an error, Ctrl-C) drops the staged files.
    """

    def __init__(self, out: str | os.PathLike[str]) -> None:
        self.out = Path(out)
        self._stage: Path | None = None
        self._names: list[str] = []
        self._created = False
        self._committed = False

    def __enter__(self) -> ResultSet:
        self._created = not self.out.exists()
        self.out.mkdir(parents=True, exist_ok=True)
        self._stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=self.out))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._stage is not None:
            shutil.rmtree(self._stage, ignore_errors=True)
            self._stage = None
        if self._created and not self._committed:
            with contextlib.suppress(OSError):  # only when empty: nothing else was there
                self.out.rmdir()

    @property
    def stage(self) -> Path:
        """The staging folder (exists inside the ``with`` block)."""
        if self._stage is None:
            raise RuntimeError("ResultSet is used outside its with block")
        return self._stage

    def path(self, name: str) -> str:
        """The staged path of result file ``name`` (relative to ``out``)."""
        self._names.append(name)
        staged = self.stage / name
        staged.parent.mkdir(parents=True, exist_ok=True)
        return os.fspath(staged)

    def final(self, name: str) -> str:
        """Where ``name`` will lie after :meth:`commit`."""
        return os.fspath(self.out / name)

    def adopt_folder(self) -> list[str]:
        """Register every file found in the staging folder (for writers that choose names)."""
        found = sorted(
            os.fspath(p.relative_to(self.stage)) for p in self.stage.rglob("*") if p.is_file()
        )
        for name in found:
            if name not in self._names:
                self._names.append(name)
        return found

    def commit(self) -> list[str]:
        """Move every staged file to its final name; returns the final paths."""
        written = []
        with deferred_interrupt():
            for name in self._names:
                src = self.stage / name
                if not src.is_file():
                    continue
                dst = self.out / name
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
                written.append(os.fspath(dst))
            self._committed = True
        return written


# ----------------------------------------------------------------------- policies
def preflight_policies(specs: list[str], prog: str) -> None:
    """Check every ``ppo:PATH`` spec before any rollout; say when a shipped one is used.

    A path with a folder part must exist; a bare name may resolve to a checkpoint shipped
    with the package, and a note on stderr then says which file is used.

    Raises:
        ImportError: the training extra is missing (with the install hint).
        FileNotFoundError, ValueError: the checkpoint is missing or unusable (one line
            naming the file and the problem).
    """
    for spec in specs:
        if spec.startswith("rllib:") and spec[6:]:
            _preflight_rllib(spec)
            continue
        if not spec.startswith("ppo:") or not spec[4:]:
            continue
        try:
            import stable_baselines3  # noqa: F401

            from formation_env.training.policy import (
                check_checkpoint,
                is_shipped_name,
                shipped_checkpoint_dir,
            )
        except ImportError as exc:
            raise ImportError(f"{spec} needs the training extra: {TRAIN_HINT} ({exc})") from None
        info = check_checkpoint(spec[4:])
        path = Path(info["path"])
        if is_shipped_name(spec[4:]) and path.parent == shipped_checkpoint_dir():
            print(
                f"{prog}: note: {spec} is the checkpoint shipped with the package ({path})",
                file=sys.stderr,
            )


def _preflight_rllib(spec: str) -> None:
    """``rllib:PATH``: RLlib installed and PATH an RLlib checkpoint folder, before any rollout."""
    try:
        import ray.rllib  # noqa: F401

        from formation_env.training.rllib_policy import check_rllib_checkpoint
    except ImportError as exc:
        raise ImportError(
            f'{spec} needs RLlib: pip install -e ".[rllib]" in the repository checkout ({exc})'
        ) from None
    check_rllib_checkpoint(spec[6:])


def add_ray_arguments(parser: argparse.ArgumentParser) -> None:
    """``--workers`` and ``--address``, the flags of every subcommand's ``--backend ray``."""
    parser.add_argument(
        "--workers",
        type=int,
        metavar="K",
        help="--backend ray: number of Ray tasks (default: the CPUs of the Ray cluster)",
    )
    parser.add_argument(
        "--address",
        metavar="ADDR",
        help="--backend ray: join this Ray cluster ('auto': the one `ray start --head` "
        "started; default: start Ray on this machine)",
    )
