"""Crash-safe dataset saves: a process killed inside or between the writes leaves a loadable file (the old one
or the new one, never a torn one or a CSV paired with another save's metadata), and its temporaries are
removed by the next save or load."""

import multiprocessing as mp
import os

import numpy as np
import pytest

from sb3_offline.datasets import DatasetError, OfflineDataset, as_dataset
from sb3_offline.datasets.cache import temporaries
from sb3_offline.datasets.tabular import meta_path

FORMATS = ("npz", "h5", "parquet", "csv")


def _ds(reward: float, n: int = 12) -> OfflineDataset:
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(n + 1, 3)).astype(np.float32)
    return OfflineDataset(
        obs[:-1],
        rng.integers(0, 3, n),
        np.full(n, reward, np.float32),
        obs[1:],
        np.arange(n) == n - 1,
        action_masks=np.ones((n, 3), bool),
        next_action_masks=np.ones((n, 3), bool),
        metadata={"version": reward},
    )


def _crash_in_child(target, fn) -> None:
    """Runs ``fn`` in a forked child that dies (``os._exit``) where ``fn`` says; returns once it is dead."""
    proc = mp.get_context("fork").Process(target=fn, args=(str(target),))
    proc.start()
    proc.join(30)
    assert proc.exitcode == 17, f"the child should have been killed mid-save (exit code {proc.exitcode})"


def _die_on_replace(n_ok: int, reward: float = 2.0):
    """A save (of ``_ds(reward)``) that is killed at its (n_ok + 1)-th ``os.replace`` (0: before any rename)."""

    def child(path: str) -> None:
        calls = {"n": 0}
        real = os.replace

        def replace(src, dst):
            if calls["n"] >= n_ok:
                os._exit(17)
            calls["n"] += 1
            real(src, dst)

        os.replace = replace
        _ds(reward).save(path)
        os._exit(0)

    return child


def _die_mid_write(path: str) -> None:
    """A save killed while writing: the temporary holds half a file."""
    import sb3_offline.common.atomic as atomic

    def torn(p):
        with open(p, "r+b") as f:
            f.truncate(max(os.path.getsize(p) // 2, 1))
        os._exit(17)

    atomic.fsync_file = torn  # called right after the bytes are written, before the rename
    import sb3_offline.datasets.tabular as tabular

    tabular.fsync_file = torn
    _ds(2.0).save(path)
    os._exit(0)


@pytest.mark.parametrize("ext", FORMATS)
def test_killed_before_rename_keeps_old_file_and_next_save_cleans_up(tmp_path, ext):
    path = tmp_path / f"d.{ext}"
    _ds(1.0).save(path)
    _crash_in_child(path, _die_on_replace(0))
    assert temporaries(path) or (ext == "csv" and temporaries(meta_path(path)))  # the killed save's leftovers
    back = as_dataset(str(path))  # the old dataset, whole
    assert back.metadata["version"] == 1.0 and float(back.rewards[0]) == 1.0
    assert temporaries(path) == [] and (ext != "csv" or temporaries(meta_path(path)) == [])  # cleaned on load
    _crash_in_child(path, _die_on_replace(0))
    _ds(3.0).save(path)  # and on save
    assert temporaries(path) == [] and (ext != "csv" or temporaries(meta_path(path)) == [])
    assert as_dataset(str(path)).metadata["version"] == 3.0


@pytest.mark.parametrize("ext", FORMATS)
def test_killed_inside_the_write_keeps_old_file(tmp_path, ext):
    path = tmp_path / f"d.{ext}"
    _ds(1.0).save(path)
    _crash_in_child(path, _die_mid_write)
    back = as_dataset(str(path))
    assert back.metadata["version"] == 1.0 and float(back.rewards[0]) == 1.0
    assert [p.name for p in tmp_path.iterdir() if ".tmp-" in p.name] == []


def test_csv_killed_between_the_two_renames_is_completed_not_mixed(tmp_path):
    """The sidecar (with the new CSV's sha256) is in place, the CSV rename never happened: the next load reads the
    new rows with the new metadata (completing the save from its temporary), never new metadata with old rows."""
    path = tmp_path / "d.csv"
    _ds(1.0).save(path)
    _crash_in_child(path, _die_on_replace(1))
    back = as_dataset(str(path))
    assert back.metadata["version"] == 2.0 and np.all(back.rewards == 2.0)
    assert temporaries(path) == [] and temporaries(meta_path(path)) == []
    assert as_dataset(str(path)).metadata["version"] == 2.0  # and the pair is complete on disk now


def test_csv_two_interrupted_saves_in_a_row_stay_consistent(tmp_path):
    """Killed between the renames, then killed again before any rename: the pair is still the second save's."""
    path = tmp_path / "d.csv"
    _ds(1.0).save(path)
    _crash_in_child(path, _die_on_replace(1))
    _crash_in_child(path, _die_on_replace(0, reward=3.0))  # other rows, other checksum
    back = as_dataset(str(path))
    assert back.metadata["version"] == 2.0 and np.all(back.rewards == 2.0)


def test_csv_with_metadata_of_another_save_is_refused(tmp_path):
    """A CSV and a .meta.json from different saves (e.g. the temporary of the interrupted save was deleted, or the
    CSV was replaced by hand) raise a DatasetError instead of pairing rows with the wrong metadata."""
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    _ds(1.0).save(a)
    _ds(2.0).save(b)
    os.replace(meta_path(b), meta_path(a))  # a's rows, b's metadata
    with pytest.raises(DatasetError, match="csv_sha256"):
        as_dataset(str(a))


def test_minari_export_killed_midway_leaves_no_half_dataset(tmp_path, monkeypatch):
    from sb3_offline.datasets.formats import load_minari, to_minari

    root = tmp_path / "minari"
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(root))
    ds = _ds(1.0)

    def child(_: str) -> None:
        from minari.dataset.minari_storage import MinariStorage

        real, calls = MinariStorage.update_metadata, []

        def die(self, *a, **k):  # the 2nd call: episodes written, the export not finished
            calls.append(1)
            if len(calls) == 2:
                os._exit(17)
            real(self, *a, **k)

        MinariStorage.update_metadata = die
        to_minari(ds, "toy/crash-v0")
        os._exit(0)

    _crash_in_child(root, child)
    assert not (root / "toy" / "crash-v0").exists()  # nothing half-written where Minari looks
    with pytest.raises(DatasetError, match="unknown id"):
        as_dataset("toy/crash-v0")
    to_minari(ds, "toy/crash-v0")  # the id is free, and the killed export's staging folder is removed
    assert [p.name for p in tmp_path.iterdir()] == ["minari"]
    back = load_minari("toy/crash-v0")
    assert back.rewards.tobytes() == ds.rewards.tobytes() and back.metadata["version"] == 1.0
