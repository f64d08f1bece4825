"""``--pin COMMIT``: run the runner from a git worktree of one commit, so that work on the code goes on beside it.

A long run (hours of the thesis protocol) imports its code once, but a row must name the commit that made it,
and a tree being edited is dirty. ``--pin`` checks the commit out into its own worktree (``git worktree add
--detach``, under ``$SB3_OFFLINE_WORKTREES`` or ``~/.cache/sb3_offline/worktrees/<hash>``), then runs the same
command there with ``--results`` pointing back at this tree's results folder, so that the rows land where they
are committed from. The child checks that every package it imports comes from the worktree.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

from .store import LOGGER, REPO, tree_state

WORKTREES_ENV = "SB3_OFFLINE_WORKTREES"
#: set in the child's environment: the worktree it must import from
PINNED_ENV = "SB3_OFFLINE_PINNED_TREE"
PACKAGES = ("benchmarks.thesis", "sb3_offline", "sb3_offline_lunarlander", "hvac_gym")


def worktrees_dir() -> Path:
    default = Path.home() / ".cache" / "sb3_offline" / "worktrees"
    return Path(os.environ.get(WORKTREES_ENV) or default).expanduser()


def resolve(commit: str, repo: Path = REPO) -> str:
    """The full hash of ``commit`` (a hash, ``HEAD``, a tag), or SystemExit naming it."""
    out = subprocess.run(
        ["git", "rev-parse", "--verify", "--quiet", f"{commit}^{{commit}}"], cwd=repo, capture_output=True, text=True
    )
    if out.returncode != 0 or not out.stdout.strip():
        raise SystemExit(f"--pin {commit!r}: not a commit of {repo}")
    return out.stdout.strip()


def ensure_worktree(commit: str, repo: Path = REPO, root: Path | None = None) -> Path:
    """A clean worktree of ``commit`` (created if missing, reused if it is already there and clean)."""
    full = resolve(commit, repo)
    path = (root or worktrees_dir()) / full[:12]
    if path.exists():
        head, changed = tree_state(path)
        if head != full[:12] or changed:
            raise SystemExit(f"worktree {path} is not a clean checkout of {full[:12]} (HEAD {head}, changed {changed})")
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    subprocess.run(["git", "worktree", "add", "--detach", str(path), full], cwd=repo, check=True, capture_output=True)
    LOGGER.info("worktree of %s at %s", full[:12], path)
    return path


def strip_options(argv: list[str], names: tuple[str, ...] = ("--pin", "--results")) -> list[str]:
    """``argv`` without the options ``names`` and their values (``--name X`` or ``--name=X``)."""
    out, skip = [], False
    for item in argv:
        if skip:
            skip = False
        elif item in names:
            skip = True
        elif not any(item.startswith(f"{name}=") for name in names):
            out.append(item)
    return out


def run_pinned(commit: str, argv: list[str], results: str | None) -> int:
    """Runs ``python -m benchmarks.thesis argv`` in the worktree of ``commit`` (its ``--pin`` left out), with its
    rows in ``results`` (made absolute) or, by default, in this tree's ``benchmarks/results/thesis``. Returns
    the child's exit code."""
    tree = ensure_worktree(commit)
    target = Path(results).resolve() if results is not None else REPO / "benchmarks" / "results" / "thesis"
    args = [*strip_options(argv), "--results", str(target)]
    path = os.pathsep.join(p for p in (str(tree), os.environ.get("PYTHONPATH", "")) if p)
    env = {**os.environ, PINNED_ENV: str(tree), "PYTHONPATH": path}
    LOGGER.info("running from the pinned worktree %s: %s", tree, " ".join(args))
    return subprocess.call([sys.executable, "-m", "benchmarks.thesis", *args], cwd=tree, env=env)


def check_pinned_imports() -> None:
    """In a pinned child: SystemExit unless every package of the project is imported from the worktree (an
    editable install elsewhere would otherwise run other code under this commit's name)."""
    tree = os.environ.get(PINNED_ENV)
    if not tree:
        return
    import importlib

    root = Path(tree).resolve()
    for name in PACKAGES:
        module = importlib.import_module(name)
        where = Path(module.__file__ or "").resolve()
        if root not in where.parents:
            raise SystemExit(f"pinned run: {name} was imported from {where}, not from the worktree {root}")
