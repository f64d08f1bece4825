"""The mutation benchmark's bookkeeping (benchmarks/mutation/run.py): rechecking only the earlier survivors
(``--survivors-of``) and combining several reports (``--combine``). No mutmut run: pure functions only."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType

import pytest

REPO = Path(__file__).resolve().parents[1]


def _runner() -> ModuleType:
    spec = importlib.util.spec_from_file_location("mutation_runner_under_test", REPO / "benchmarks/mutation/run.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


run = _runner()

#: a new-format entry (every status recorded): two killed, one survivor, one no-tests, one not checked,
#: one excused (survived)
STATUSES = {
    "m.x_f__mutmut_1": "killed",
    "m.x_f__mutmut_2": "survived",
    "m.xǁCǁg__mutmut_1": "timeout",
    "m.xǁCǁg__mutmut_2": "no tests",
    "m.x_h__mutmut_1": "survived",
    "m.x_h__mutmut_2": "not checked",
}
EXCUSED = {"m.x_h__mutmut_1": "same behaviour"}


def _entry(statuses: dict[str, str] = STATUSES, excused: dict[str, str] = EXCUSED) -> dict:
    return {**run.score(statuses, excused), "file": "m.py", "seconds": 10.0, "survivor_diffs": {}}


def test_score_records_every_status() -> None:
    entry = _entry()
    assert entry["statuses"] == dict(sorted(STATUSES.items()))
    assert run.known_statuses(entry) == STATUSES


def test_rerun_names_are_survivors_and_not_checked_only() -> None:
    entry = _entry()
    # killed / timeout stay killed; the excused one keeps its recorded status
    assert run.rerun_names(entry) == ["m.x_f__mutmut_2", "m.x_h__mutmut_2", "m.xǁCǁg__mutmut_2"]


def test_merge_keeps_kills_and_takes_the_rerun_statuses() -> None:
    entry = _entry()
    checked = run.rerun_names(entry)
    # the fresh run lists every mutant; the ones it did not recheck are "not checked" there
    rerun = {name: "not checked" for name in STATUSES}
    rerun.update({"m.x_f__mutmut_2": "killed", "m.xǁCǁg__mutmut_2": "survived", "m.x_h__mutmut_2": "timeout"})
    merged = run.merge_rerun(entry, rerun, checked)
    assert merged == {
        "m.x_f__mutmut_1": "killed",  # killed before: stays killed although the rerun says "not checked"
        "m.x_f__mutmut_2": "killed",
        "m.xǁCǁg__mutmut_1": "timeout",
        "m.xǁCǁg__mutmut_2": "survived",  # the rerun's status replaces "no tests"
        "m.x_h__mutmut_1": "survived",  # excused: not rechecked, old status kept
        "m.x_h__mutmut_2": "timeout",
    }
    scored = run.score(merged, EXCUSED)
    assert (scored["scored"], scored["killed"]) == (5, 4)
    assert scored["survivors"] == {"m.xǁCǁg__mutmut_2": "survived"}


def test_merge_infers_the_kills_of_an_entry_without_statuses() -> None:
    entry = _entry(excused={})
    del entry["statuses"]  # the format before statuses were recorded: survivors, not_checked and a total only
    checked = run.rerun_names(entry)
    assert checked == ["m.x_f__mutmut_2", "m.x_h__mutmut_1", "m.x_h__mutmut_2", "m.xǁCǁg__mutmut_2"]
    rerun = {name: ("killed" if name in checked else "not checked") for name in STATUSES}
    merged = run.merge_rerun(entry, rerun, checked)
    # the two not listed as survivors or not checked were killed before; they are "killed" now
    assert merged["m.x_f__mutmut_1"] == "killed" and merged["m.xǁCǁg__mutmut_1"] == "killed"
    assert all(merged[name] == "killed" for name in checked)


def test_merge_refuses_a_changed_source() -> None:
    entry = _entry()
    checked = run.rerun_names(entry)
    grown = {**{name: "not checked" for name in STATUSES}, "m.x_f__mutmut_3": "killed"}
    with pytest.raises(ValueError, match="source changed"):
        run.merge_rerun(entry, grown, checked)
    old = _entry()
    del old["statuses"]
    with pytest.raises(ValueError, match="source changed"):  # 5 mutants now, 6 before
        run.merge_rerun(old, {name: "killed" for name in list(STATUSES)[:5]}, checked)
    with pytest.raises(ValueError, match="not mutants of the file"):
        run.merge_rerun(entry, {name: "killed" for name in STATUSES}, [*checked, "m.x_zz__mutmut_1"])


def test_combine_merges_modules_later_replaces_earlier(tmp_path: Path) -> None:
    a = {"mutmut": "3.8.1", "modules": {"td3bc": _entry(), "buffers": _entry(excused={})}}
    b = {"mutmut": "3.8.1", "modules": {"td3bc": {**_entry(excused={}), "seconds": 99.0}}}
    combined, notes = run.combine_reports([("a", a), ("b", b)])
    assert set(combined["modules"]) == {"td3bc", "buffers"}
    assert combined["modules"]["td3bc"]["seconds"] == 99.0
    assert combined["combined_from"] == {"td3bc": "b", "buffers": "a"}
    assert combined["mutmut"] == "3.8.1"
    assert notes == ["td3bc: the entry of b replaces the one of a"]
    with pytest.raises(ValueError, match="'modules'"):
        run.combine_reports([("c", {"mutmut": "3.8.1"})])


def test_combine_command_writes_json_and_markdown(tmp_path: Path) -> None:
    for name, key in (("p1", "td3bc"), ("p2", "td4bc")):
        (tmp_path / name).mkdir()
        report = {"mutmut": "3.8.1", "modules": {key: _entry()}}
        (tmp_path / name / "mutation.json").write_text(json.dumps(report))
    out = tmp_path / "all"
    assert run.main(["--combine", str(tmp_path / "p1"), str(tmp_path / "p2" / "mutation.json"), "--out", str(out)]) == 0
    written = json.loads((out / "mutation.json").read_text())
    assert set(written["modules"]) == {"td3bc", "td4bc"}
    text = (out / "mutation.md").read_text()
    assert "| td3bc |" in text and "| td4bc |" in text and "## Survivors: td4bc" in text
    assert not list(out.glob(".*partial"))
    with pytest.raises(FileNotFoundError, match="no mutation report"):
        run.main(["--combine", str(tmp_path / "missing"), "--out", str(out)])
    with pytest.raises(SystemExit):  # --combine needs --out
        run.main(["--combine", str(tmp_path / "p1")])


def _fake_mutmut(monkeypatch: pytest.MonkeyPatch, listed: dict[str, str]) -> list[list[str]]:
    """Replaces the work-folder copy and the mutmut calls of run_module; returns the commands it was given."""
    commands: list[list[str]] = []

    def fake_run(command, **kwargs):
        commands.append(list(command))
        stdout = ""
        if command[3] == "results":
            stdout = "\n".join(f"    {name}: {status}" for name, status in listed.items())
        elif command[3] == "show":
            stdout = f"--- a\n+++ b\n@@ -1 +1 @@\n-x = 1\n+x = 2  # {command[4]}\n"
        return run.subprocess.CompletedProcess(command, 0, stdout=stdout, stderr="")

    monkeypatch.setattr(run.subprocess, "run", fake_run)
    monkeypatch.setattr(run, "prepare_work", lambda work, entry: work.mkdir(parents=True, exist_ok=True))
    monkeypatch.setattr(run, "load_equivalent", lambda: {"mod": dict(EXCUSED)})
    return commands


def test_survivors_of_reruns_only_the_earlier_survivors_and_merges(tmp_path, monkeypatch):
    entry = {"file": "sb3_offline/td3bc/td3bc.py", "tests": ["tests/x.py"]}
    previous = {**_entry(), "source_sha256": run.source_digest(REPO / entry["file"])}
    rerun = {name: "not checked" for name in STATUSES}
    rerun.update({"m.x_f__mutmut_2": "killed", "m.xǁCǁg__mutmut_2": "survived", "m.x_h__mutmut_2": "killed"})
    commands = _fake_mutmut(monkeypatch, rerun)
    result = run.run_module("mod", entry, tmp_path / "work", 1, None, previous=previous)
    mutmut_run = next(c for c in commands if c[3] == "run")
    assert mutmut_run[4:] == ["--max-children", "1", *run.rerun_names(previous)]  # exact names, nothing else
    assert result["statuses"]["m.x_f__mutmut_1"] == "killed"  # not rechecked: the earlier kill stands
    assert (result["scored"], result["killed"]) == (5, 4) and list(result["survivors"]) == ["m.xǁCǁg__mutmut_2"]
    assert "m.xǁCǁg__mutmut_2" in result["survivor_diffs"]["m.xǁCǁg__mutmut_2"]
    assert result["survivors_of"] == {"rechecked": 3, "seconds_before": 10.0}
    assert result["source_sha256"] == previous["source_sha256"]
    # a changed source is refused before anything runs
    with pytest.raises(ValueError, match="changed since the earlier run"):
        run.run_module("mod", entry, tmp_path / "work", 1, None, previous={**previous, "source_sha256": "0" * 64})
    # nothing left to recheck: the earlier result stands, mutmut is not run
    done = {**run.score({"m.x_f__mutmut_1": "killed"}, {}), "file": entry["file"], "seconds": 3.0}
    commands.clear()
    assert run.run_module("mod", entry, tmp_path / "work", 1, None, previous=done)["killed"] == 1
    assert commands == []
