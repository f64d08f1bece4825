"""Where a benchmark writes its results: a fresh run folder, never the tracked result files by accident.

``benchmarks/results/*.json`` are the committed reference figures. A benchmark run writes to
``benchmarks/results/runs/<UTC time>/`` (git-ignored) unless ``--out`` names a file or folder, so a quick try
with other options never dirties the checkout; to update a committed figure, name it with ``--out``.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

#: the committed results
RESULTS = Path(__file__).resolve().parent / "results"
#: git-ignored (``runs/`` in .gitignore): one sub-folder per run
RUNS = RESULTS / "runs"


def run_folder(root: Path | None = None) -> Path:
    """A new folder ``root/<UTC time>[-k]`` (created; ``-k`` added when two runs start in the same second).

    :param root: where run folders go (default :data:`RUNS`)
    """
    root = RUNS if root is None else root
    stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%SZ")
    for k in range(1000):
        folder = root / (stamp if k == 0 else f"{stamp}-{k}")
        try:
            folder.mkdir(parents=True, exist_ok=False)
            return folder
        except FileExistsError:
            continue
    raise FileExistsError(f"no free run folder for {stamp} under {root}")


def output_path(out: str | Path | None, default_name: str) -> Path:
    """The file a benchmark writes: ``out`` if given (its folder created; a folder gets ``default_name``
    inside), else ``default_name`` in a new :func:`run_folder`.

    :param out: the ``--out`` argument (file, existing folder, or ``None``)
    :param default_name: file name inside a folder, e.g. ``"speed.json"``
    """
    if out is None:
        return run_folder() / default_name
    path = Path(out)
    if path.is_dir():
        return path / default_name
    path.parent.mkdir(parents=True, exist_ok=True)
    return path


def output_folder(out: str | Path | None) -> Path:
    """The folder a benchmark writes several files to: ``out`` if given (created), else a new run folder."""
    if out is None:
        return run_folder()
    path = Path(out)
    path.mkdir(parents=True, exist_ok=True)
    return path
