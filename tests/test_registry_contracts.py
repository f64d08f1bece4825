"""Contracts of the dataset registry (``sb3_offline.datasets.registry``) stated one by one: quick mode, where the
cache lives, registration, id suggestions, what a cached file must pass to be used, and what the generator must do
(issue 14, mutation score)."""

from __future__ import annotations

import logging
import warnings
from pathlib import Path

import numpy as np
import pytest
from gymnasium import spaces

from sb3_offline.datasets import DatasetError, OfflineDataset, registry
from sb3_offline.datasets.cache import checksum_path, verify_checksum, write_checksum


def _tiny(reward: float = 1.0, n: int = 6) -> OfflineDataset:
    obs = np.arange(2 * (n + 1), dtype=np.float32).reshape(n + 1, 2)
    return OfflineDataset(obs[:-1], np.arange(n) % 2, np.full(n, reward), obs[1:], np.arange(n) == n - 1)


class _Gen:
    """A generator that records its calls and writes ``_tiny(reward)`` to ``<directory>/<name>``."""

    def __init__(self, name: str, reward: float = 1.0, write: bool = True) -> None:
        self.name, self.reward, self.write = name, reward, write
        self.calls: list[tuple[Path, bool]] = []

    def __call__(self, directory: Path, quick: bool) -> None:
        self.calls.append((Path(directory), quick))
        if self.write:
            Path(directory).mkdir(parents=True, exist_ok=True)
            _tiny(self.reward).save(Path(directory) / self.name)


@pytest.fixture(autouse=True)
def _own_registry(monkeypatch) -> None:
    """Each test sees only the ids it registers (the entry-point plugins count as loaded)."""
    monkeypatch.setattr(registry, "_REGISTRY", {})
    monkeypatch.setattr(registry, "_plugins_loaded", True)


@pytest.fixture
def cache(tmp_path, monkeypatch) -> Path:
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(registry.QUICK_ENV, raising=False)
    return tmp_path / "cache"


@pytest.mark.parametrize("value", ["1", "true", "TRUE", "Yes", "on", "ON"])
def test_quick_mode_is_on_for_true_words_in_any_case(monkeypatch, value):
    monkeypatch.setenv(registry.QUICK_ENV, value)
    assert registry.quick_mode() is True


@pytest.mark.parametrize("value", ["", "0", "false", "no", "off", "2", "quick"])
def test_quick_mode_is_off_otherwise(monkeypatch, value):
    monkeypatch.setenv(registry.QUICK_ENV, value)
    assert registry.quick_mode() is False
    monkeypatch.delenv(registry.QUICK_ENV)
    assert registry.quick_mode() is False


def test_cache_dir_is_the_cache_root_and_quick_versions_live_in_quick(cache):
    assert registry.cache_dir() == cache and registry.cache_dir(False) == cache
    assert registry.cache_dir(True) == cache / "quick"


def test_spec_relative_path_default_string_and_callable():
    gen = _Gen("x")
    assert registry.DatasetSpec("toy-a-v0", gen).relative_path == "toy-a-v0.npz"
    assert registry.DatasetSpec("toy-a-v0", gen, filename="sub/a.h5").relative_path == "sub/a.h5"
    assert registry.DatasetSpec("toy-a-v0", gen, filename=lambda: "made/by/call.npz").relative_path == (
        "made/by/call.npz"
    )


def test_register_refuses_a_taken_id_unless_overwrite_and_keeps_every_field(cache):
    first, second = _Gen("toy-reg-v0.npz"), _Gen("toy-reg-v0.npz")
    registry.register_dataset("toy-reg-v0", first, "first", overwrite=True)
    with pytest.raises(ValueError, match=r"dataset id 'toy-reg-v0' is already registered"):
        registry.register_dataset("toy-reg-v0", second)
    assert registry._REGISTRY["toy-reg-v0"].generator is first  # the refused call changed nothing
    registry.register_dataset("toy-reg-v0", second, "second", overwrite=True, filename="f/g.npz", group="grp")
    spec = registry._REGISTRY["toy-reg-v0"]
    assert (spec.id, spec.generator, spec.description, spec.filename, spec.group) == (
        "toy-reg-v0",
        second,
        "second",
        "f/g.npz",
        "grp",
    )
    ids = registry.list_datasets()
    assert "toy-reg-v0" in ids and ids == sorted(ids)


def test_suggestions_are_the_closest_ids_best_first_and_at_most_n(cache):
    for name in ("hopper-medium-v2", "hopper-medium-expert-v2", "walker-medium-v2", "ant-random-v0"):
        registry.register_dataset(name, _Gen(name + ".npz"))
    best = ["hopper-medium-v2", "hopper-medium-expert-v2", "walker-medium-v2"]
    assert registry.suggest_ids("hoper-medium-v2") == best
    assert registry.suggest_ids("hoper-medium-v2", n=1) == ["hopper-medium-v2"]
    assert registry.suggest_ids("hoper-medium-v2", n=2) == ["hopper-medium-v2", "hopper-medium-expert-v2"]
    assert registry.suggest_ids("zzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzzz") == []


def test_suggestions_ignore_case_and_separators_when_nothing_is_close(cache):
    registry.register_dataset("toy-Sep-A-B-C-D-E-v0", _Gen("s.npz"), overwrite=True)
    # raw difflib ratio of these two is below the 0.5 cutoff; without case and separators they match
    assert registry.suggest_ids("TOY_SEP__a__b__c__d__e__V0") == ["toy-Sep-A-B-C-D-E-v0"]


def test_unknown_id_error_names_the_id_the_closest_ids_and_all_registered(cache):
    registry.register_dataset("toy-unknown-base-v0", _Gen("u.npz"), overwrite=True)
    err = registry.unknown_id_error("toy-unknown-bsae-v0")
    assert isinstance(err, DatasetError)
    assert (err.source, err.field, err.got) == ("toy-unknown-bsae-v0", "<id>", "unknown id")
    assert "did you mean 'toy-unknown-base-v0'? " in err.expected
    assert f"registered: {', '.join(registry.list_datasets())}), an existing file" in err.expected
    assert "namespace/name id of a local Minari dataset" in err.expected
    far = registry.unknown_id_error("q" * 40)
    assert "did you mean" not in far.expected and far.expected.startswith("a registered dataset id (registered: ")


def test_dataset_path_of_registered_ids_plain_and_quick(cache, monkeypatch):
    registry.register_dataset("toy-path-v0", _Gen("x"), overwrite=True)
    registry.register_dataset("toy-path-v1", _Gen("x"), overwrite=True, filename="deep/name.h5")
    assert registry.dataset_path("toy-path-v0") == cache / "toy-path-v0.npz"
    assert registry.dataset_path("toy-path-v0", quick=True) == cache / "quick" / "toy-path-v0.npz"
    assert registry.dataset_path("toy-path-v1", quick=False) == cache / "deep" / "name.h5"
    monkeypatch.setenv(registry.QUICK_ENV, "1")
    assert registry.dataset_path("toy-path-v0") == cache / "quick" / "toy-path-v0.npz"
    assert registry.dataset_path("toy-path-v0", quick=False) == cache / "toy-path-v0.npz"
    with pytest.raises(DatasetError, match="unknown id"):
        registry.dataset_path("toy-path-not-registered-v0")
    assert not cache.exists()  # nothing is created


def test_generator_gets_the_cache_directory_and_the_quick_flag(cache, monkeypatch):
    gen = _Gen("toy-gen-v0.npz", reward=3.0)
    registry.register_dataset("toy-gen-v0", gen, overwrite=True)
    ds = registry.load_registered("toy-gen-v0", quick=True)
    assert gen.calls == [(cache / "quick", True)]
    np.testing.assert_array_equal(ds.rewards, _tiny(3.0).rewards)
    assert verify_checksum(cache / "quick" / "toy-gen-v0.npz") and not (cache / "toy-gen-v0.npz").exists()
    monkeypatch.setenv(registry.QUICK_ENV, "yes")  # quick=None reads the environment
    registry.load_registered("toy-gen-v0")
    assert gen.calls == [(cache / "quick", True)]  # cached and verified: not generated again
    registry.load_registered("toy-gen-v0", quick=False)
    assert gen.calls[-1] == (cache, False) and len(gen.calls) == 2


def test_generation_lock_is_named_by_the_group_or_else_the_id(cache):
    registry.register_dataset("toy-lock-a-v0", _Gen("toy-lock-a-v0.npz"), overwrite=True)
    registry.register_dataset("toy-lock-b-v0", _Gen("toy-lock-b-v0.npz"), overwrite=True, group="toy-family")
    registry.load_registered("toy-lock-a-v0")
    registry.load_registered("toy-lock-b-v0")
    locks = sorted(p.name for p in (cache / ".locks").iterdir())
    assert locks == ["toy-family.lock", "toy-lock-a-v0.lock"]


def test_loader_keywords_reach_the_loader_on_every_path(cache):
    registry.register_dataset("toy-kw-v0", _Gen("toy-kw-v0.npz"), overwrite=True)
    box = spaces.Box(-100.0, 100.0, (2,), np.float32)
    fresh = registry.load_registered("toy-kw-v0", observation_space=box)  # generated
    cached = registry.load_registered("toy-kw-v0", observation_space=box)  # verified fast path
    regen = registry.load_registered("toy-kw-v0", regenerate=True, observation_space=box)
    for ds in (fresh, cached, regen):
        assert ds.observation_space == box


def test_regenerate_true_generates_even_a_verified_copy(cache):
    gen = _Gen("toy-regen-v0.npz")
    registry.register_dataset("toy-regen-v0", gen, overwrite=True)
    registry.load_registered("toy-regen-v0")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # regenerating on request is not a warning
        registry.load_registered("toy-regen-v0", regenerate=True)
    assert len(gen.calls) == 2 and verify_checksum(cache / "toy-regen-v0.npz")


def test_a_generator_that_writes_nothing_is_an_error_naming_the_file(cache):
    registry.register_dataset("toy-nofile-v0", _Gen("elsewhere.npz"), overwrite=True)
    with pytest.raises(DatasetError) as err:
        registry.load_registered("toy-nofile-v0")
    path = cache / "toy-nofile-v0.npz"
    assert (err.value.source, err.value.field, err.value.got) == (str(path), "<file>", "no file")
    assert "the generator of toy-nofile-v0 to write this file" in err.value.expected
    assert not checksum_path(path).exists()


def test_a_generated_file_that_does_not_load_is_not_checksummed(cache):
    def bad(directory: Path, quick: bool) -> None:
        directory.mkdir(parents=True, exist_ok=True)
        (directory / "toy-bad-v0.npz").write_bytes(b"not an npz")

    registry.register_dataset("toy-bad-v0", bad, overwrite=True)
    with pytest.raises(DatasetError):
        registry.load_registered("toy-bad-v0")
    assert not checksum_path(cache / "toy-bad-v0.npz").exists()


def test_a_cached_file_is_regenerated_with_a_warning_that_says_why(cache):
    gen = _Gen("toy-why-v0.npz", reward=2.0)
    registry.register_dataset("toy-why-v0", gen, overwrite=True)
    path = cache / "toy-why-v0.npz"
    registry.load_registered("toy-why-v0")
    checksum_path(path).unlink()
    with pytest.warns(UserWarning, match=rf"cached {path} of toy-why-v0 has no checksum; regenerating"):
        registry.load_registered("toy-why-v0")
    _tiny(reward=-1.0).save(path)
    with pytest.warns(UserWarning, match=rf"cached {path} of toy-why-v0 does not match its checksum; regenerating"):
        ds = registry.load_registered("toy-why-v0")
    np.testing.assert_array_equal(ds.rewards, _tiny(2.0).rewards)
    path.write_bytes(b"junk")
    write_checksum(path)  # checksum matches, but the file does not load
    with pytest.warns(UserWarning, match=rf"cached {path} of toy-why-v0 does not load \(.*\); regenerating"):
        ds = registry.load_registered("toy-why-v0")
    np.testing.assert_array_equal(ds.rewards, _tiny(2.0).rewards)
    assert len(gen.calls) == 4 and verify_checksum(path)


def test_load_cached_of_a_missing_file_is_none_without_a_warning(cache):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert registry._load_cached(cache / "absent.npz", "toy-absent-v0") is None


def test_a_stale_checksum_is_removed_before_generation(cache):
    seen: list[bool] = []

    def gen(directory: Path, quick: bool) -> None:
        seen.append(checksum_path(directory / "toy-side-v0.npz").exists())
        _tiny().save(directory / "toy-side-v0.npz")

    registry.register_dataset("toy-side-v0", gen, overwrite=True)
    cache.mkdir(parents=True)
    checksum_path(cache / "toy-side-v0.npz").write_text("0" * 64 + "  toy-side-v0.npz\n")
    registry.load_registered("toy-side-v0")
    assert seen == [False]  # a crash inside the generator cannot leave the old checksum next to a new file


class _EntryPoint:
    def __init__(self, name: str, target) -> None:
        self.name, self.value, self._target = name, f"pkg.mod:{name}", target

    def load(self):
        if isinstance(self._target, Exception):
            raise self._target
        return self._target


def test_plugins_are_loaded_once_and_a_broken_one_is_skipped_with_a_warning(monkeypatch):
    calls: list[str] = []
    eps = [
        _EntryPoint("broken", ImportError("no module named nowhere")),
        _EntryPoint("good", lambda: calls.append("good")),
    ]
    asked: list[str] = []

    def entry_points(group: str):
        asked.append(group)
        return eps

    monkeypatch.setattr(registry.importlib.metadata, "entry_points", entry_points)
    monkeypatch.setattr(registry, "_plugins_loaded", False)
    message = r"dataset plugin 'broken' \(pkg\.mod:broken\) failed to load: no module named"
    with pytest.warns(UserWarning, match=message):
        registry.load_plugins()
    assert calls == ["good"] and asked == ["sb3_offline.datasets"]
    registry.load_plugins()
    registry.list_datasets()
    assert calls == ["good"] and asked == ["sb3_offline.datasets"]  # later calls do nothing


#: ids whose raw spelling is far from the query's (separators swapped, case changed) but equal without them
_SEP_ID = "w" + "_" * 8 + "x" + "-" * 8 + "y"
_SEP_QUERY = "W" + "-" * 8 + "X" + "_" * 8 + "Y"


def test_suggestions_drop_case_and_every_separator_only_when_nothing_is_close():
    # raw ratio 0.42 (< 0.5); without case, '-' and '_' both are "wxy": a match, however many separators
    registry.register_dataset(_SEP_ID, _Gen("s.npz"))
    registry.register_dataset(_SEP_ID + "abcde", _Gen("t.npz"))  # "wxyabcde": ratio 0.55 to "wxy", above 0.5
    registry.register_dataset(_SEP_ID + "z", _Gen("u.npz"))  # "wxyz": 0.86
    assert registry.suggest_ids(_SEP_QUERY) == [_SEP_ID, _SEP_ID + "z", _SEP_ID + "abcde"]
    assert registry.suggest_ids(_SEP_QUERY, n=1) == [_SEP_ID]
    assert registry.suggest_ids(_SEP_QUERY, n=2) == [_SEP_ID, _SEP_ID + "z"]


def test_a_raw_match_at_the_cutoff_wins_over_the_normalised_comparison():
    registry.register_dataset("ab-cd", _Gen("a.npz"))  # raw ratio to "ab-xyz": 0.55; without '-': 0.44
    registry.register_dataset("abxyzq", _Gen("b.npz"))  # only close without separators ("abxyz" vs "abxyzq")
    assert registry.suggest_ids("ab-xyz") == ["abxyzq", "ab-cd"]
    assert registry.suggest_ids("ab-xyz", n=1) == ["abxyzq"]
    registry._REGISTRY.pop("abxyzq")
    assert registry.suggest_ids("ab-xyz") == ["ab-cd"]  # raw cutoff 0.5: kept although normalised it is 0.44


def test_suggestions_default_to_three():
    for name in ("toy-a-v0", "toy-b-v0", "toy-c-v0", "toy-d-v0", "toy-e-v0"):
        registry.register_dataset(name, _Gen(name + ".npz"))
    assert len(registry.suggest_ids("toy-z-v0")) == 3 and len(registry.suggest_ids("toy-z-v0", n=5)) == 5


def test_unknown_id_error_text_in_full():
    for name in ("toy-base-v0", "toy-base-v1", "zzz-other"):
        registry.register_dataset(name, _Gen(name + ".npz"))
    assert registry.unknown_id_error("toy-base-v0x").expected == (
        "a registered dataset id (did you mean 'toy-base-v0' or 'toy-base-v1'? registered: toy-base-v0, toy-base-v1, "
        "zzz-other), an existing file or directory, or the namespace/name id of a local Minari dataset"
    )


def test_description_defaults_to_empty():
    registry.register_dataset("toy-desc-v0", _Gen("d.npz"))
    assert registry._REGISTRY["toy-desc-v0"].description == ""
    assert registry._REGISTRY["toy-desc-v0"].filename is None and registry._REGISTRY["toy-desc-v0"].group is None


def test_a_file_generated_by_another_process_while_waiting_for_the_lock_is_loaded_not_regenerated(cache, monkeypatch):
    gen = _Gen("toy-race-v0.npz")
    registry.register_dataset("toy-race-v0", gen)
    real_lock = registry.cache_lock

    def lock_after_another_process_wrote_it(path):
        lock = real_lock(path)
        _tiny(reward=4.0).save(cache / "toy-race-v0.npz")  # the other process finished while this one waited
        write_checksum(cache / "toy-race-v0.npz")
        return lock

    monkeypatch.setattr(registry, "cache_lock", lock_after_another_process_wrote_it)
    box = spaces.Box(-100.0, 100.0, (2,), np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ds = registry.load_registered("toy-race-v0", observation_space=box)
    assert gen.calls == [] and ds.observation_space == box
    np.testing.assert_array_equal(ds.rewards, _tiny(4.0).rewards)


def test_generation_logs_say_what_is_generated_where_and_count_files(cache, caplog):
    registry.register_dataset("toy-said-v0", _Gen("toy-said-v0.npz"))
    with caplog.at_level(logging.INFO, logger="sb3_offline.progress"):
        registry.load_registered("toy-said-v0")
    lines = [r.getMessage() for r in caplog.records if r.name == "sb3_offline.progress"]
    desc = f"generating dataset toy-said-v0 (first use; cached in {cache / 'toy-said-v0.npz'})"
    assert lines[0] == f"{desc}: started" and lines[-1].startswith(f"{desc}: done, 1 files in ")
