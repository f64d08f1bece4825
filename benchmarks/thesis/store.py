"""Where the runner keeps its work: one JSON-lines file of finished rows per protocol, checkpoints of
running models, and the provenance (commit, machine) stamped on every row.

Layout under ``<results>/<protocol>/`` (``<results>`` defaults to ``benchmarks/results/thesis``):

* ``rows.jsonl``: one JSON object per finished (table, config, seed), appended under a file lock and
  fsynced; a line cut by a kill is skipped when reading (and isolated by a newline before the next append);
* ``checkpoints/<run>/seed<k>/``: ``state.json`` (step, curves so far, which model file) and the model
  zips it names; ``snap-<steps>.zip`` are the HVAC milestone models that fine-tuning starts from;
* ``report.md`` and ``figures/*.png``: written by ``--report`` from ``rows.jsonl`` alone.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import logging
import os
import platform
import re
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch as th

from sb3_offline.common.atomic import atomic_write_text

try:  # POSIX advisory locks; elsewhere the runner still works, without protection against a 2nd process
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

LOGGER = logging.getLogger("benchmarks.thesis")
REPO = Path(__file__).resolve().parents[2]
DEFAULT_RESULTS = REPO / "benchmarks" / "results" / "thesis"


#: paths whose changes do not make a tree "dirty": the runner's own output (rows, checkpoints, reports)
RESULT_PATHS = ("benchmarks/results",)


class DirtyTreeError(RuntimeError):
    """The code that would make a row differs from every commit (tracked files changed)."""


def _git(*args: str, repo: Path = REPO) -> str:
    try:
        out = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, timeout=10, check=True)
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip()


def tree_state(repo: Path = REPO) -> tuple[str, list[str]]:
    """``(commit, changed)``: the 12-hex short hash of HEAD (``unknown`` outside git) and the tracked files that
    differ from it, leaving out :data:`RESULT_PATHS` (rows written meanwhile are not code)."""
    head = _git("rev-parse", "--short=12", "HEAD", repo=repo)
    if not head:
        return "unknown", []
    excluded = [f":(exclude){p}" for p in RESULT_PATHS]
    changed = _git("diff", "--name-only", "HEAD", "--", ".", *excluded, repo=repo)  # staged or not
    return head, [line for line in changed.splitlines() if line.strip()]


def versions() -> dict[str, Any]:
    """Versions of what shapes a row's numbers: the libraries, the HVAC simulator and its dataset cache."""
    import gymnasium
    import numpy
    import stable_baselines3

    import hvac_gym
    import sb3_offline
    from hvac_gym.offline.datasets import DATASET_VERSION

    return {
        "sb3_offline": sb3_offline.__version__,
        "hvac_simulator": hvac_gym.SIMULATOR_VERSION,
        "hvac_dataset_cache": DATASET_VERSION,
        "stable_baselines3": stable_baselines3.__version__,
        "gymnasium": gymnasium.__version__,
        "torch": th.__version__,
        "numpy": numpy.__version__,
    }


#: CPU features that decide which float kernels torch runs (two CPUs of one model name can differ in them, and then
#: the same seed trains to other last digits)
ISA_FLAGS = ("avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def machine() -> dict[str, Any]:
    """What ran the row: host, CPU model, its vector extensions and count, torch version and threads."""
    cpu = platform.processor() or ""
    flags: list[str] = []
    with contextlib.suppress(OSError):
        lines = Path("/proc/cpuinfo").read_text().splitlines()
        cpu = next((ln.split(":", 1)[1].strip() for ln in lines if ln.startswith("model name")), cpu)
        present = next((set(ln.split(":", 1)[1].split()) for ln in lines if ln.startswith("flags")), set())
        flags = [f for f in ISA_FLAGS if f in present]
    return {
        "cpu_flags": flags,
        "host": platform.node(),
        "cpu": cpu,
        "cpu_count": os.cpu_count(),
        "torch": th.__version__,
        "torch_threads": th.get_num_threads(),
        "python": platform.python_version(),
    }


def is_dirty(row: dict[str, Any]) -> bool:
    """Whether a row was made from a tree that differs from its commit (marked, or an older ``-dirty`` hash)."""
    return bool(row.get("dirty")) or str(row.get("commit", "")).endswith("-dirty")


def utc_now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


@contextlib.contextmanager
def file_lock(path: Path, blocking: bool = True) -> Iterator[bool]:
    """An exclusive advisory lock on ``path`` (created if needed); yields whether it was acquired
    (always True when ``blocking``)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a+") as handle:
        if fcntl is None:
            yield True
            return
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            yield False
            return
        try:
            yield True
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


def safe_name(text: str) -> str:
    """A run id as a folder name: ``TD4BC|lunar...|lr=3e-4`` -> ``TD4BC__lunar..._lr-3e-4``."""
    return re.sub(r"[^A-Za-z0-9.+-]+", "_", text.replace("|", "__").replace("=", "-")).strip("_")


class ResultStore:
    """The rows and checkpoints of one protocol.

    :param root: the results folder (``benchmarks/results/thesis`` by default)
    :param protocol: protocol name; rows and checkpoints live in ``root/protocol`` (``root/protocol-tag``)
    :param tag: optional name of a variant of the protocol's runs (e.g. another HVAC engine)
    :param allow_dirty: write rows from a tree whose tracked code differs from HEAD (they are marked
        ``"dirty": true`` and the report leaves them out unless asked); otherwise :meth:`append` refuses
    :param backend: where the rows live instead of ``rows.jsonl``: an object with ``read() -> list[dict]`` and
        ``write(row) -> bool`` (``benchmarks.thesis.distributed.OptunaRows``: a study on an RDB server shared by
        many machines); checkpoints stay under ``root`` either way
    """

    def __init__(
        self,
        root: str | os.PathLike[str] | None,
        protocol: str,
        tag: str | None = None,
        allow_dirty: bool = False,
        backend: Any = None,
    ) -> None:
        self.root = Path(root) if root is not None else DEFAULT_RESULTS
        self.protocol = protocol
        self.tag = tag
        self.folder = self.root / (protocol if not tag else f"{protocol}-{safe_name(tag)}")
        self.rows_path = self.folder / "rows.jsonl"
        self.allow_dirty = allow_dirty
        self.backend = backend
        self._provenance: dict[str, Any] | None = None

    # ------------------------------------------------------------------ rows
    def rows(self) -> list[dict[str, Any]]:
        """Every complete row of the file, in order; lines that do not parse (a write cut by a kill) are
        skipped with a warning naming the line number."""
        if self.backend is not None:
            return [r for r in self.backend.read() if isinstance(r, dict) and "run_id" in r and "seed" in r]
        if not self.rows_path.exists():
            return []
        rows = []
        with open(self.rows_path, encoding="utf-8") as f:
            for number, line in enumerate(f, start=1):
                line = line.strip()
                if not line:
                    continue
                try:
                    row = json.loads(line)
                except json.JSONDecodeError:
                    LOGGER.warning(
                        "%s line %d is not a complete JSON row (interrupted write?): skipped", self.rows_path, number
                    )
                    continue
                if isinstance(row, dict) and "run_id" in row and "seed" in row:
                    rows.append(row)
        return rows

    def done(self) -> set[tuple[str, int]]:
        """``(run_id, seed)`` of every finished row."""
        return {(r["run_id"], int(r["seed"])) for r in self.rows()}

    def provenance(self) -> dict[str, Any]:
        """What every row of this process is stamped with, read once (the code a process runs is the code it
        imported at its start): commit, whether the tree was dirty, versions, machine, torch threads."""
        if self._provenance is None:
            head, changed = tree_state()
            self._provenance = {
                "commit": head,
                "dirty": bool(changed),
                "versions": versions(),
                "machine": machine(),
            }
            if changed:
                self._provenance["dirty_files"] = changed[:20]
        return self._provenance

    def check_clean(self) -> None:
        """Raises :class:`DirtyTreeError` naming the changed files when the tree is dirty and dirty rows are
        not allowed (the runner calls it before any work, :meth:`append` before every row)."""
        prov = self.provenance()
        if prov["dirty"] and not self.allow_dirty:
            files = ", ".join(prov.get("dirty_files", []))
            raise DirtyTreeError(
                f"the working tree differs from commit {prov['commit']} ({files}): a row must come from a commit. "
                "Commit first, or run from a pinned worktree (--pin COMMIT), or pass --allow-dirty to write rows "
                "marked dirty (the report leaves them out unless --include-dirty)"
            )

    def append(self, row: dict[str, Any]) -> bool:
        """Appends ``row`` (stamped with protocol, commit, machine and time) unless a row with the same
        ``(run_id, seed)`` is already there; returns whether it was written. Refuses a dirty tree unless
        ``allow_dirty`` (:meth:`check_clean`)."""
        self.check_clean()
        row = {**row, "protocol": self.protocol, "tag": self.tag, **self.provenance(), "finished_utc": utc_now()}
        if self.backend is not None:
            return bool(self.backend.write(row))
        line = json.dumps(row, separators=(",", ":"), allow_nan=True)
        self.folder.mkdir(parents=True, exist_ok=True)
        with file_lock(self.folder / ".rows.lock"):
            if (row["run_id"], int(row["seed"])) in self.done():
                LOGGER.info(
                    "row %s seed %s is already in %s: not written twice", row["run_id"], row["seed"], self.rows_path
                )
                return False
            with open(self.rows_path, "a+b") as f:
                f.seek(0, os.SEEK_END)
                if f.tell() > 0:
                    f.seek(-1, os.SEEK_END)
                    if f.read(1) != b"\n":  # a line cut by a kill: close it so that it stays one bad line
                        f.write(b"\n")
                f.write(line.encode("utf-8") + b"\n")
                f.flush()
                os.fsync(f.fileno())
        return True

    # ------------------------------------------------------------------ checkpoints
    def checkpoint_dir(self, run_key: str, seed: int) -> Path:
        return self.folder / "checkpoints" / safe_name(run_key) / f"seed{seed}"

    @contextlib.contextmanager
    def claim(self, run_key: str, seed: int, wait: bool = False) -> Iterator[bool]:
        """Lock of one (run, seed) against other runner processes: yields False when another process is
        working on it (or, with ``wait``, waits for it to finish)."""
        with file_lock(self.checkpoint_dir(run_key, seed) / ".lock", blocking=wait) as got:
            yield got


def read_state(folder: Path) -> dict[str, Any] | None:
    """The checkpoint state of a run, or None when there is none (or it does not parse)."""
    path = folder / "state.json"
    if not path.exists():
        return None
    try:
        state = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        LOGGER.warning("checkpoint state %s does not load (%s): starting that run afresh", path, exc)
        return None
    model = folder / str(state.get("model", ""))
    if not model.is_file():
        LOGGER.warning("checkpoint %s names a missing model %s: starting that run afresh", path, model)
        return None
    return state


def write_state(folder: Path, state: dict[str, Any]) -> None:
    """Writes ``state.json`` atomically, then removes model files it no longer names (milestone
    snapshots ``snap-*.zip`` are kept)."""
    atomic_write_text(folder / "state.json", json.dumps(state, allow_nan=True))
    for old in folder.glob("ckpt-*.zip"):
        if old.name != state.get("model"):
            with contextlib.suppress(OSError):
                old.unlink()


REPRODUCED_FILE = "reproduced.json"
#: the largest difference of a rerun row's numbers from the stored row for the stored rows to count as reproduced
REPRODUCED_TOLERANCE = 1e-6


def read_reproduced(store: ResultStore) -> dict[tuple[str, str], dict[str, Any]]:
    """``{(table, dirty commit): evidence}`` from ``<protocol folder>/reproduced.json``: the rows of a table made
    from a dirty tree whose commit, checked out clean, made one of them again to 1e-6
    (:mod:`benchmarks.thesis.reproduce`)."""
    path = store.folder / REPRODUCED_FILE
    if not path.exists():
        return {}
    try:
        entries = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not JSON ({exc})") from None
    out = {}
    for i, entry in enumerate(entries):
        missing = {"table", "commit", "clean_commit", "row", "max_abs_diff"} - set(entry)
        if missing:
            raise ValueError(f"{path}: entry {i} lacks {sorted(missing)}")
        if entry["max_abs_diff"] <= REPRODUCED_TOLERANCE:
            out[(entry["table"], entry["commit"])] = entry
    return out
