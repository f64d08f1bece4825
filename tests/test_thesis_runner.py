"""The thesis runner (``python -m benchmarks.thesis``): smoke protocol end to end, resume, report from rows."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

import sb3_offline

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # benchmarks/ is not an installed package
    sys.path.insert(0, str(REPO))

from benchmarks.thesis import engine, hvac, lunar, pinned  # noqa: E402
from benchmarks.thesis import store as store_module  # noqa: E402
from benchmarks.thesis.__main__ import main  # noqa: E402
from benchmarks.thesis.hvac import table_units  # noqa: E402
from benchmarks.thesis.protocols import SMOKE  # noqa: E402
from benchmarks.thesis.report import Report  # noqa: E402
from benchmarks.thesis.store import DirtyTreeError, ResultStore, file_lock, tree_state  # noqa: E402
from benchmarks.thesis.tables import lunar_runs  # noqa: E402
from tests._postgres import require_postgres, sweep_module  # noqa: E402

#: the git state the runner sees in these tests: they test its mechanics, whatever the state of the checkout they
#: run in (CI's clone is clean, a developer's tree seldom is); the provenance rules have tests of their own below,
#: on real git repositories
FAKE_HEAD = "7e57c0ffee00"
# the runner's CLI, in a subprocess, seeing FAKE_HEAD as a clean tree
CLI = (
    f"import sys; import benchmarks.thesis.store as s; s.tree_state = lambda repo=None: ({FAKE_HEAD!r}, []); "
    "from benchmarks.thesis.__main__ import main; sys.exit(main(sys.argv[1:]))"
)


@pytest.fixture(scope="module", autouse=True)
def _clean_tree():
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(store_module, "tree_state", lambda repo=None: (FAKE_HEAD, []))
        yield


def _env(cache: Path) -> dict[str, str]:
    env = dict(os.environ)
    env.update(SB3_OFFLINE_CACHE=str(cache), OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    return env


def _cli(args: list[str], cache: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-c", CLI, *args],
        cwd=REPO,
        env=_env(cache),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _run_smoke(root: Path) -> dict:
    cache, results = root / "cache", root / "results"
    t0 = time.perf_counter()
    proc = _cli(["6.3", "--protocol", "smoke", "--results", str(results)], cache)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lunar_s = time.perf_counter() - t0
    old = os.environ.get("SB3_OFFLINE_CACHE")
    os.environ["SB3_OFFLINE_CACHE"] = str(cache)
    try:
        t0 = time.perf_counter()
        assert main(["6.7", "--protocol", "smoke", "--results", str(results)]) == 0
        hvac_s = time.perf_counter() - t0
    finally:
        if old is None:
            os.environ.pop("SB3_OFFLINE_CACHE")
        else:
            os.environ["SB3_OFFLINE_CACHE"] = old
    return {"cache": str(cache), "results": str(results), "lunar_s": lunar_s, "hvac_s": hvac_s, "stdout": proc.stdout}


@pytest.fixture(scope="module")
def smoke(tmp_path_factory, request):
    """Table 6.3 (LunarLander, via the CLI) and Table 6.7 (HVAC, in process) under the smoke protocol, made
    once per test session even when pytest-xdist spreads this module over several workers."""
    base = tmp_path_factory.getbasetemp()
    under_xdist = hasattr(request.config, "workerinput")  # then base is per worker, its parent per session
    shared = (base.parent if under_xdist else base) / "thesis-smoke"
    shared.mkdir(parents=True, exist_ok=True)
    done = shared / "done.json"
    with file_lock(shared / ".lock"):
        if not done.exists():
            done.write_text(json.dumps(_run_smoke(shared)))
    info = json.loads(done.read_text())
    return {**info, "cache": Path(info["cache"]), "results": Path(info["results"])}


def _rows(results: Path) -> list[dict]:
    return ResultStore(results, "smoke").rows()


def test_smoke_lunarlander_table_runs_every_config_and_seed_with_thesis_scoring(smoke):
    rows = [r for r in _rows(smoke["results"]) if r["kind"] == "lunar"]
    expected = {(run.run_id, s) for run in lunar_runs("6.3") for s in SMOKE.seeds}
    assert {(r["run_id"], r["seed"]) for r in rows} == expected and len(rows) == len(expected)
    for row in rows:
        assert row["protocol"] == "smoke" and row["commit"] == FAKE_HEAD and row["dirty"] is False
        assert row["machine"]["cpu_count"] >= 1 and row["machine"]["torch_threads"] == 1
        assert row["versions"]["torch"] == torch.__version__ and row["versions"]["hvac_simulator"] >= 1
        assert row["dataset"]["sha256"] == lunar._load_dataset(row["dataset"]["source"], True).fingerprint()
        evals = row["curves"]["eval"]
        # an evaluation every eval_freq steps, and the score is the mean of the last final_evals of them
        assert [e["step"] for e in evals] == list(range(SMOKE.eval_freq, SMOKE.lunar_steps + 1, SMOKE.eval_freq))
        last = evals[-SMOKE.final_evals :]
        assert row["metrics"]["d4rl"] == pytest.approx(np.mean([e["d4rl"] for e in last]))
        ref_min, ref_max = row["dataset"]["ref_min_score"], row["dataset"]["ref_max_score"]
        for e in evals:  # the D4RL score is the normalised return of the dataset's reference scores
            assert e["d4rl"] == pytest.approx(100 * (e["return_mean"] - ref_min) / (ref_max - ref_min))
        assert row["curves"]["train"] and all("critic_loss" in p and "q_pi_mean" in p for p in row["curves"]["train"])
        assert row["config"]["algo"] == ("TD3BC" if row["config"]["variant"] == "continuous" else "TD4BC")
        assert row["batched"] is True  # the seeds of a config were trained in one train_many batch
        variant, quality = row["config"]["variant"], row["config"]["quality"]
        assert row["dataset"]["source"] == f"lunarlander-{variant}-{quality}-thesis-v0"  # the thesis-matched ids
    # each row names its transitions: one sha256 per dataset, a different one for every dataset
    shas = {(r["dataset"]["source"], r["dataset"]["sha256"]) for r in rows}
    assert len(shas) == len({r["dataset"]["source"] for r in rows}) == len({sha for _, sha in shas}) == 6
    assert all(len(sha) == 64 for _, sha in shas)
    for run in lunar_runs("6.3"):  # a finished run keeps its final model, not its resume state
        folder = ResultStore(smoke["results"], "smoke").checkpoint_dir(run.run_id, 0)
        assert (folder / "final.zip").is_file() and not (folder / "state.json").exists()
    assert "| TD3-BC |" in smoke["stdout"] and "102.36 ± 0.25" in smoke["stdout"]  # ours next to Table 6.3's


def test_smoke_hvac_table_has_every_row_with_year_metrics(smoke):
    rows = {(r["run_id"], r["seed"]): r for r in _rows(smoke["results"]) if r["kind"] == "hvac"}
    units = table_units("6.7", SMOKE, SMOKE.seeds)
    assert {(u[0], u[2]) for u in units} <= set(rows)
    kinds = {type(u[3]).__name__ if not isinstance(u[3], str) else u[3] for u in units}
    assert kinds == {"baseline", "offline", "online", "FinetuneConfig"}
    for run_id, _, seed, _ in units:
        row = rows[(run_id, seed)]
        returns = row["curves"]["returns"]
        assert len(returns) == SMOKE.hvac_eval_episodes and np.isfinite(returns).all()
        assert row["metrics"]["12m"] == pytest.approx(np.mean(returns))
        july = [r for r, d in zip(returns, row["curves"]["dates"], strict=True) if d >= "2017-07-01"]
        assert july and row["metrics"]["6m"] == pytest.approx(np.mean(july))
        counts = np.asarray(row["curves"]["action_counts"]["winter"]) + row["curves"]["action_counts"]["summer"]
        assert counts.shape == (15, 50) and counts.sum() > 0
    for row in rows.values():  # the transitions each row's policy came from, by sha256 (none for TD4 online)
        data = row["config"].get("data")
        if data in ("fqi", "pi-const"):
            expected = hvac.hvac_dataset(row["config"]["zone"], data, SMOKE).fingerprint()
            assert row["dataset"]["sha256"] == expected and row["dataset"]["cache_version"] >= 1
        else:
            assert row["dataset"]["sha256"] is None
    # the offline run kept a copy at every milestone, and wrote Table 6.6's rows on the way
    for steps in SMOKE.hvac_steps:
        assert (f"TD4BC|hvac-E-pi-const-2016|steps={steps}", 0) in rows


def test_interrupted_hvac_run_keeps_its_milestone_rows_and_resumes_to_the_same_rows(smoke, tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    store = ResultStore(tmp_path / "r", "smoke")
    key, second = "TD4BC|hvac-E-pi-const-2016|offline", SMOKE.hvac_steps[1]

    def interrupt(run_key: str, seed: int, step: int) -> None:
        if (run_key, seed, step) == (key, 0, second):
            raise KeyboardInterrupt("simulated kill once the second milestone is on disk")

    monkeypatch.setattr(engine, "FAULT_HOOK", interrupt)
    with pytest.raises(KeyboardInterrupt):
        hvac.run_offline(store, "pi-const", "E", 0, SMOKE, "cpu")
    # the milestones passed before the kill have their rows already, written while training went on
    assert [r["config"]["steps"] for r in store.rows()] == list(SMOKE.hvac_steps[:2])
    lines = store.rows_path.read_text().splitlines(keepends=True)
    store.rows_path.write_text(lines[0])  # as if killed between the second milestone's copy and its row
    state_path = store.checkpoint_dir(key, 0) / "state.json"
    state = json.loads(state_path.read_text())
    del state["milestone_seconds"]  # a state written before they were recorded: its rows take them pro rata
    state_path.write_text(json.dumps(state))
    monkeypatch.setattr(engine, "FAULT_HOOK", None)
    assert hvac.run_offline(store, "pi-const", "E", 0, SMOKE, "cpu")
    rows = store.rows()
    assert [r["config"]["steps"] for r in rows] == list(SMOKE.hvac_steps)  # each once
    assert [r["resumed_from_step"] for r in rows] == [0, 0] + [second] * (len(SMOKE.hvac_steps) - 2)
    assert state["step"] == second and rows[1]["train_seconds"] == pytest.approx(state["train_seconds"], abs=0.01)
    # the kill changed nothing: every milestone's 2017 returns are those of the smoke run, trained in one go
    reference = {(r["run_id"], r["seed"]): r for r in ResultStore(smoke["results"], "smoke").rows()}

    # training statistics are means over log_freq steps; the first window after the resume holds only the
    # steps since, so compare the windows wholly after it (the last milestone's row has some)
    def after(train: list[dict]) -> list[dict]:
        return [t for t in train if t["step"] - SMOKE.log_freq >= second]

    for row in rows:
        assert row["train_seconds"] > 0 and all(t["step"] <= row["config"]["steps"] for t in row["curves"]["train"])
        assert row["curves"]["returns"] == pytest.approx(reference[(row["run_id"], 0)]["curves"]["returns"])
        assert after(row["curves"]["train"]) == after(reference[(row["run_id"], 0)]["curves"]["train"])
    assert after(rows[-1]["curves"]["train"])


def test_rerun_skips_finished_rows(smoke, tmp_path):
    store = ResultStore(smoke["results"], "smoke")
    before = store.rows_path.read_bytes()
    proc = _cli(["6.3", "--protocol", "smoke", "--results", str(smoke["results"])], smoke["cache"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "0 (config, seed) runs to do" in proc.stderr
    assert store.rows_path.read_bytes() == before


def test_rows_of_regenerated_data_are_named_on_a_rerun_and_in_the_report(smoke, tmp_path, monkeypatch):
    copy = ResultStore(tmp_path / "results", "smoke")
    copy.folder.mkdir(parents=True)
    rows = [json.loads(line) for line in (smoke["results"] / "smoke" / "rows.jsonl").read_text().splitlines()]
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    runs = lunar_runs("6.3")
    copy.rows_path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert lunar.warn_other_data(copy, runs, SMOKE, {}) == []  # every row on the transitions on disk
    stale = runs[1].run_id
    for row in rows:
        if row["run_id"] == stale and row["seed"] == 0:
            row["dataset"]["sha256"] = "f" * 64  # as if trained before the data were regenerated
    copy.rows_path.write_text("".join(json.dumps(r) + "\n" for r in rows))
    messages = lunar.warn_other_data(copy, runs, SMOKE, {})
    assert len(messages) == 1 and messages[0].startswith(stale) and "ffffffffffff" in messages[0]
    assert str(copy.rows_path) in messages[0]
    text = Report(copy).lunar_table("6.3")  # the two transitions of that dataset show as two entries
    assert "sha256 ffffffffffff" in text and text.count("sha256 ") == 7


def test_report_is_rebuilt_from_the_rows_alone(smoke, tmp_path):
    copy = tmp_path / "results"
    (copy / "smoke").mkdir(parents=True)
    (copy / "smoke" / "rows.jsonl").write_bytes((smoke["results"] / "smoke" / "rows.jsonl").read_bytes())
    proc = _cli(["--report", "--protocol", "smoke", "--results", str(copy)], smoke["cache"])
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = (copy / "smoke" / "report.md").read_text()
    rows = ResultStore(copy, "smoke").rows()
    td3 = [r["metrics"]["d4rl"] for r in rows if r["run_id"] == lunar_runs("6.3")[0].run_id]
    assert f"{np.mean(td3):.2f} ± {np.std(td3):.2f}" in text
    for needle in ("## Table 6.3", "## Table 6.7", "26.48 ± 2.62", "-336.75 ± 4.63", "TD4 Online"):
        assert needle in text
    figures = {p.name for p in (copy / "smoke" / "figures").glob("*.png")}
    assert {"table6.3-random.png", "table6.7-deltas-E.png", "table6.6-training.png"} <= figures
    assert any(name.startswith("table6.7-heatmap-TD4-BC-FTC") for name in figures)
    assert all((copy / "smoke" / "figures" / n).stat().st_size > 1000 for n in figures)


def test_report_docs_rewrites_only_the_marked_block(smoke, tmp_path):
    copy = tmp_path / "results"
    (copy / "smoke").mkdir(parents=True)
    (copy / "smoke" / "rows.jsonl").write_bytes((smoke["results"] / "smoke" / "rows.jsonl").read_bytes())
    doc = tmp_path / "docs" / "thesis.md"
    doc.parent.mkdir()
    begin = "<!-- thesis-report smoke: begin (written by --report --docs; edits below are lost) -->"
    end = "<!-- thesis-report smoke: end -->"
    doc.write_text(f"# Prose kept\n\nabove\n\n{begin}\nstale table\n{end}\n\nbelow, kept\n")
    args = ["--report", "--protocol", "smoke", "--results", str(copy), "--docs", str(doc), "6.3"]
    assert main(args) == 0
    text = doc.read_text()
    assert text.startswith("# Prose kept\n\nabove\n\n" + begin) and text.endswith(end + "\n\nbelow, kept\n")
    assert "stale table" not in text and "### Table 6.3" in text and "### Table 6.7" not in text
    assert "26.48 ± 2.62" in text
    links = [part.split(")")[0] for part in text.split("](")[1:]]
    assert links and all((doc.parent / link).is_file() for link in links), links
    assert main(args) == 0  # idempotent: one block, not two
    assert doc.read_text().count(begin) == 1
    unmarked = tmp_path / "plain.md"
    unmarked.write_text("no markers\n")
    with pytest.raises(SystemExit, match="plain.md: expected one"):
        main(["--report", "--protocol", "smoke", "--results", str(copy), "--docs", str(unmarked), "6.3"])
    assert unmarked.read_text() == "no markers\n"


def test_interrupted_run_keeps_its_rows_and_resumes_from_its_checkpoint(smoke, tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))  # the datasets made by the smoke run
    monkeypatch.setattr(lunar, "batched_trainer", lambda: None)  # the one-by-one path (a batch: the test below)
    args = ["6.3", "--protocol", "smoke", "--results", str(tmp_path / "r"), "--max-runs", "3"]
    target = (lunar_runs("6.3")[0].run_id, 1)  # the second unit: TD3-BC random, seed 1

    def interrupt(run_key: str, seed: int, step: int) -> None:
        if (run_key, seed) == target and step == SMOKE.checkpoint_freq:
            raise KeyboardInterrupt("simulated kill after the first checkpoint")

    monkeypatch.setattr(engine, "FAULT_HOOK", interrupt)
    with pytest.raises(KeyboardInterrupt):
        main(args)
    store = ResultStore(tmp_path / "r", "smoke")
    first = store.rows_path.read_text().splitlines()
    assert len(first) == 1 and json.loads(first[0])["seed"] == 0
    monkeypatch.setattr(engine, "FAULT_HOOK", None)
    assert main(args) == 0
    lines = store.rows_path.read_text().splitlines()
    assert lines[0] == first[0]  # the row written before the interruption is kept as it was
    rows = [json.loads(line) for line in lines]
    keys = [(r["run_id"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == 1 + 3  # --max-runs counts the new runs of one call
    resumed = rows[keys.index(target)]
    assert resumed["resumed_from_step"] == SMOKE.checkpoint_freq
    steps = [e["step"] for e in resumed["curves"]["eval"]]
    assert steps == list(range(SMOKE.eval_freq, SMOKE.lunar_steps + 1, SMOKE.eval_freq))
    assert all(r["resumed_from_step"] == 0 for r in rows if (r["run_id"], r["seed"]) != target)


def test_killed_process_resumes_without_duplicate_rows(smoke, tmp_path):
    results, cache = tmp_path / "r", smoke["cache"]
    args = [sys.executable, "-c", CLI, "6.3", "--protocol", "smoke", "--results", str(results), "--max-runs", "6"]
    store = ResultStore(results, "smoke")
    proc = subprocess.Popen(args, cwd=REPO, env=_env(cache), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and proc.poll() is None and len(store.rows()) < 1:
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        time.sleep(0.3)  # into the next run
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    written = store.rows()
    assert 1 <= len(written) < 6
    done = subprocess.run(args[:-1] + ["1"], cwd=REPO, env=_env(cache), capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = store.rows()
    keys = [(r["run_id"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == len(written) + 1  # --max-runs counts the new runs of one call
    assert rows[: len(written)] == written


def test_a_line_cut_by_a_kill_is_skipped_and_isolated(tmp_path):
    store = ResultStore(tmp_path, "smoke")
    assert store.append({"run_id": "a", "seed": 0, "metrics": {}})
    with open(store.rows_path, "a") as f:
        f.write('{"run_id": "b", "seed": 0, "metr')  # a write cut short
    assert [r["run_id"] for r in store.rows()] == ["a"]
    assert store.append({"run_id": "b", "seed": 0, "metrics": {}})
    assert not store.append({"run_id": "a", "seed": 0, "metrics": {}})  # no duplicate
    assert [(r["run_id"], r["seed"]) for r in store.rows()] == [("a", 0), ("b", 0)]


class _FakeModel:
    def save(self, path) -> None:
        Path(path).write_bytes(b"model")


def _fake_result(seeds, total_steps, eval_freq):
    """What ``train_many`` returns (``TrainManyResult``'s fields): run ``s`` returns ``-100 + s`` throughout."""
    steps = list(range(eval_freq, total_steps + 1, eval_freq))
    evaluations = [
        {"steps": steps, "mean_return": [-100.0 + s] * len(steps), "std_return": [0.0] * len(steps)} for s in seeds
    ]
    logs = [{"step": [total_steps], "critic_loss": [1.5], "q_pi_mean": [2.5]} for _ in seeds]
    return SimpleNamespace(models=[_FakeModel() for _ in seeds], logs=logs, evaluations=evaluations)


def test_batched_trainer_is_used_when_the_library_has_one(smoke, tmp_path, monkeypatch):
    """With ``sb3_offline.train_many`` present, the seeds of a run go through it in one call."""
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    calls = []

    def fake_train_many(algo_class, dataset, seeds, total_steps, **kwargs):
        calls.append((algo_class.__name__, list(seeds), total_steps, kwargs["eval_freq"]))
        envs = [kwargs["eval_env"]() for _ in range(2)]  # a factory: train_many makes K x n envs with it
        assert envs[0] is not envs[1] and kwargs["checkpoint_freq"] == SMOKE.checkpoint_freq
        return _fake_result(seeds, total_steps, kwargs["eval_freq"])

    monkeypatch.setattr(sb3_offline, "train_many", fake_train_many, raising=False)
    assert lunar.batched_trainer() is fake_train_many
    assert main(["6.3", "--protocol", "smoke", "--results", str(tmp_path / "r"), "--max-runs", "2"]) == 0
    rows = ResultStore(tmp_path / "r", "smoke").rows()
    assert calls == [("TD3BC", [0, 1], SMOKE.lunar_steps, SMOKE.eval_freq)]
    assert [r["batched"] for r in rows] == [True, True]
    assert [r["metrics"]["return"] for r in rows] == [-100.0, -99.0]
    assert rows[0]["curves"]["train"] == [{"step": SMOKE.lunar_steps, "critic_loss": 1.5, "q_pi_mean": 2.5}]
    run = lunar_runs("6.3")[0]
    store = ResultStore(tmp_path / "r", "smoke")
    assert (store.checkpoint_dir(run.run_id, 1) / "final.zip").read_bytes() == b"model"


def test_only_runs_the_configs_whose_run_id_matches(smoke, tmp_path, monkeypatch):
    """``--only`` lets two processes split a table: here the TD4-BC medium config alone, then TD3-BC's."""
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    calls = []

    def fake_train_many(algo_class, dataset, seeds, total_steps, **kwargs):
        calls.append((algo_class.__name__, list(seeds)))
        return _fake_result(seeds, total_steps, kwargs["eval_freq"])

    monkeypatch.setattr(sb3_offline, "train_many", fake_train_many, raising=False)
    args = ["6.3", "--protocol", "smoke", "--results", str(tmp_path / "r")]
    assert main([*args, "--only", "TD4BC|lunarlander-discrete-medium|*"]) == 0
    store = ResultStore(tmp_path / "r", "smoke")
    td4_medium = [r.run_id for r in lunar_runs("6.3") if r.algo == "TD4BC" and r.quality == "medium"]
    assert len(td4_medium) == 1 and {row["run_id"] for row in store.rows()} == set(td4_medium)
    assert calls == [("TD4BC", [0, 1])]
    assert main([*args, "--only", "TD3BC*", "--only", "nothing"]) == 0
    assert [c[0] for c in calls] == ["TD4BC"] + ["TD3BC"] * 3
    assert len(store.rows()) == 2 * 4  # TD4-BC medium and TD3-BC's three datasets, 2 seeds each


def test_a_killed_batch_resumes_from_its_last_checkpoint(smoke, tmp_path, monkeypatch):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    resumed = []

    def killed(algo_class, dataset, seeds, total_steps, **kwargs):
        (Path(kwargs["checkpoint_path"]) / "batch_100_steps.pt").write_bytes(b"state")
        raise KeyboardInterrupt  # the process is stopped after its checkpoint at step 100

    def resuming(algo_class, dataset, seeds, total_steps, **kwargs):
        resumed.append(kwargs["resume_from"])
        return _fake_result(seeds, total_steps, kwargs["eval_freq"])

    args = ["6.3", "--protocol", "smoke", "--results", str(tmp_path / "r"), "--max-runs", "2"]
    monkeypatch.setattr(sb3_offline, "train_many", killed, raising=False)
    with pytest.raises(KeyboardInterrupt):
        main(args)
    store = ResultStore(tmp_path / "r", "smoke")
    assert store.rows() == []
    monkeypatch.setattr(sb3_offline, "train_many", resuming, raising=False)
    assert main(args) == 0
    folder = lunar.batch_dir(store, lunar_runs("6.3")[0], [0, 1])
    assert resumed == [folder / "batch_100_steps.pt"] and not folder.exists()  # checkpoints go once the rows exist
    assert [r["resumed_from_step"] for r in store.rows()] == [100, 100]


def test_an_unfinished_batch_is_reported_from_its_checkpoint_apart_from_the_table(smoke, tmp_path, monkeypatch, caplog):
    """A batch killed after its first checkpoint: --plan and --report show how far it got and its score so far
    (from the checkpoint), the table stays empty, and the finished rerun leaves no trace of it."""
    from benchmarks.thesis.plan import plan
    from benchmarks.thesis.progress import done_fraction, in_flight
    from benchmarks.thesis.tables import THESIS_LUNAR

    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(smoke["cache"]))
    real = sb3_offline.train_many

    def killed(*args, **kwargs):
        log = kwargs["on_eval"]

        def on_eval(step, evaluations):
            log(step, evaluations)
            if step > SMOKE.checkpoint_freq:
                raise KeyboardInterrupt  # stopped between the first checkpoint and the end
            if step == SMOKE.eval_freq:  # an older checkpoint, pruned once the one of step 100 exists
                (Path(kwargs["checkpoint_path"]) / "batch_10_steps.pt").write_bytes(b"old")

        return real(*args, **{**kwargs, "on_eval": on_eval})

    args = ["6.3", "--protocol", "smoke", "--results", str(tmp_path / "r"), "--max-runs", "2"]
    store = ResultStore(tmp_path / "r", "smoke")
    monkeypatch.setattr(sb3_offline, "train_many", killed)
    with caplog.at_level("INFO", logger="benchmarks.thesis"), pytest.raises(KeyboardInterrupt):
        main(args)
    run = lunar_runs("6.3")[0]
    assert f"{run.run_id} seeds [0, 1]: step {SMOKE.eval_freq}/{SMOKE.lunar_steps}, D4RL now" in caplog.text
    assert store.rows() == []
    folder = lunar.batch_dir(store, lunar_runs("6.3")[0], [0, 1])
    assert [p.name for p in folder.glob("batch_*")] == [f"batch_{SMOKE.checkpoint_freq}_steps.pt"]
    checkpoint = folder / f"batch_{SMOKE.checkpoint_freq}_steps.pt"
    os.utime(checkpoint, (0, 0))  # a cloned checkpoint's file time is its checkout's, not when it was saved
    (item,) = in_flight(store, ("6.3",))
    saved = torch.load(checkpoint, weights_only=True)["saved_utc"]
    assert item.saved_utc == saved.replace("T", " ")[:16] and not item.saved_utc.startswith("1970")
    assert item.run == run and item.seeds == (0, 1) and item.batched and item.step == SMOKE.checkpoint_freq
    assert item.eval_steps.tolist() == [SMOKE.eval_freq, 2 * SMOKE.eval_freq] and item.d4rl.shape == (2, 2)
    mean, std = item.so_far(SMOKE.final_evals)
    assert mean == pytest.approx(item.d4rl.mean()) and std >= 0  # both evaluations count (fewer than 10)
    assert item.thesis() == THESIS_LUNAR["6.3"]["TD3-BC"]["random"]

    text = plan(store, ["6.3"], SMOKE, SMOKE.seeds)
    assert f"in progress: {run.run_id} seeds [0, 1] at step {SMOKE.checkpoint_freq}/{SMOKE.lunar_steps}" in text
    # the estimate counts only the steps a checkpointed run has left
    assert done_fraction([item], run.run_id, 1, SMOKE.lunar_steps) == SMOKE.checkpoint_freq / SMOKE.lunar_steps
    assert done_fraction([item], run.run_id, 2, SMOKE.lunar_steps) == 0.0

    report = Report(store).build(("6.3",))
    body = report.read_text()
    assert "## Runs in progress" in body and f"| 6.3 | TD3-BC | random | 0, 1 | {SMOKE.checkpoint_freq}" in body
    assert (store.folder / "figures" / "in-progress-smoke.png").stat().st_size > 0

    monkeypatch.setattr(sb3_offline, "train_many", real)
    assert main(args) == 0
    assert [r["resumed_from_step"] for r in store.rows()] == [SMOKE.checkpoint_freq] * 2
    assert in_flight(store, ("6.3",)) == []
    assert "Runs in progress" not in Report(store).build(("6.3",)).read_text()


def test_missing_full_size_dataset_is_announced_with_its_generation_time(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv("SB3_OFFLINE_CACHE", str(tmp_path))
    asked = []
    monkeypatch.setattr(lunar, "load_registered", lambda source, quick: asked.append((source, quick)) or "data")
    with caplog.at_level("WARNING", logger="benchmarks.thesis"):
        assert lunar._load_dataset.__wrapped__("lunarlander-discrete-medium-v0", False) == "data"
    assert asked == [("lunarlander-discrete-medium-v0", False)]  # obtained through the registry id
    assert "lunarlander-discrete-medium-v0" in caplog.text and f"{lunar.GENERATION_MINUTES} min" in caplog.text
    caplog.clear()
    with caplog.at_level("WARNING", logger="benchmarks.thesis"):
        lunar._load_dataset.__wrapped__("lunarlander-discrete-medium-v0", True)  # quick data: no warning
    assert "min" not in caplog.text


def test_protocols_keep_the_design_and_change_only_sizes():
    from benchmarks.thesis.protocols import PROTOCOLS, QUICK, THESIS

    assert QUICK.seeds == THESIS.seeds == (0, 1, 2, 3, 4)
    assert THESIS.lunar_steps == 1_000_000 and THESIS.eval_freq == 5_000 and THESIS.n_eval_episodes == 10
    assert THESIS.hvac_steps == (10_000, 25_000, 50_000, 75_000, 150_000) and THESIS.finetune_base == 50_000
    for p in PROTOCOLS.values():
        assert len(p.hvac_steps) == 5 and p.finetune_base in p.hvac_steps
        assert p.lunar_steps // p.eval_freq >= min(p.final_evals, 4)
    with pytest.raises(ValueError, match="unknown protocol 'fast'"):
        from benchmarks.thesis.protocols import get_protocol

        get_protocol("fast")


def test_converged_protocol_runs_lunarlander_at_a_tenth_of_the_thesis_and_only_lr_3e4():
    from benchmarks.thesis.protocols import CONVERGED, THESIS

    assert CONVERGED.lunar_steps == THESIS.lunar_steps // 10 and CONVERGED.seeds == THESIS.seeds
    assert (CONVERGED.eval_freq, CONVERGED.n_eval_episodes, CONVERGED.final_evals) == (5_000, 10, 10)
    for name in ("hvac_steps", "finetune_base", "finetunes", "fqi_baseline_seeds", "net_arch", "batch_size"):
        assert getattr(CONVERGED, name) == getattr(THESIS, name)
    runs = {t: lunar_runs(t, CONVERGED.lunar_learning_rates) for t in ("6.1", "6.2", "6.3")}
    assert [len(r) for r in runs.values()] == [9, 6, 6]
    distinct = {r.run_id for table in runs.values() for r in table}
    assert len(distinct) == 15 and all("lr=0.0003" in r for r in distinct)  # the 15 configurations


def test_protocol_description_names_every_milestone_exactly():
    from benchmarks.thesis.protocols import QUICK, SMOKE, THESIS

    assert "HVAC TD4-BC at 1k/2.5k/5k/7.5k/15k steps" in QUICK.describe()
    assert "HVAC TD4-BC at 10k/25k/50k/75k/150k steps" in THESIS.describe()
    assert "HVAC TD4-BC at 20/40/60/80/120 steps" in SMOKE.describe()


def test_plan_counts_what_is_left_and_shares_runs_between_tables(smoke, tmp_path):
    from benchmarks.thesis.plan import plan
    from benchmarks.thesis.protocols import QUICK

    text = plan(ResultStore(tmp_path, "quick"), ["6.1", "6.2", "6.3", "6.7"], QUICK, QUICK.seeds)
    assert "Table 6.1: 135 rows to do" in text  # 9 configs x 3 datasets x 5 seeds
    assert "Table 6.2: 45 rows to do" in text  # its p-freq 2 rows are 6.1's alpha 5 rows
    assert "Table 6.3: 15 rows to do" in text  # its TD4-BC row is 6.2's p-freq 3, lr 3e-4 row
    # 6.7 per zone: 5 PI-CONST baselines + 5 seeds x (offline base + FT + FTC + TD4 online)
    assert "Table 6.7: 50 rows to do" in text
    done = plan(ResultStore(smoke["results"], "smoke"), ["6.3", "6.7"], SMOKE, SMOKE.seeds)
    assert "Table 6.3: 0 rows to do" in done and "Table 6.7: 0 rows to do" in done


# ---------------------------------------------------------------------------- provenance: commits, dirty trees
def _git(repo: Path, *args: str) -> str:
    out = subprocess.run(["git", *args], cwd=repo, capture_output=True, text=True, check=True)
    return out.stdout.strip()


@pytest.fixture
def git_repo(tmp_path) -> Path:
    repo = tmp_path / "repo"
    (repo / "benchmarks" / "results").mkdir(parents=True)
    (repo / "code.py").write_text("x = 1\n")
    (repo / "benchmarks" / "results" / "rows.jsonl").write_text("")
    _git(repo, "init", "-q")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "add", ".")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "first")
    return repo


def test_tree_state_names_changed_code_but_not_results(git_repo):
    head = _git(git_repo, "rev-parse", "--short=12", "HEAD")
    assert tree_state(git_repo) == (head, [])
    (git_repo / "benchmarks" / "results" / "rows.jsonl").write_text("{}\n")  # rows written meanwhile: not code
    (git_repo / "untracked.py").write_text("y = 2\n")
    assert tree_state(git_repo) == (head, [])
    (git_repo / "code.py").write_text("x = 2\n")
    assert tree_state(git_repo) == (head, ["code.py"])
    assert tree_state(git_repo.parent / "not-a-repo") == ("unknown", [])


def _row(run_id: str = "r", seed: int = 0, **extra) -> dict:
    return {"table": "6.3", "run_id": run_id, "seed": seed, "metrics": {"d4rl": 1.0}, **extra}


def test_a_dirty_tree_writes_no_row_unless_allowed_and_then_marks_it(tmp_path, monkeypatch):
    monkeypatch.setattr(store_module, "tree_state", lambda repo=None: ("abcdef012345", ["sb3_offline/x.py"]))
    store = ResultStore(tmp_path, "smoke")
    with pytest.raises(DirtyTreeError, match=r"differs from commit abcdef012345 \(sb3_offline/x.py\).*--pin"):
        store.append(_row())
    assert not store.rows_path.exists()  # nothing half-written
    with pytest.raises(SystemExit, match="--allow-dirty"):  # the CLI refuses before any work
        main(["6.3", "--protocol", "smoke", "--results", str(tmp_path)])
    allowed = ResultStore(tmp_path, "smoke", allow_dirty=True)
    assert allowed.append(_row())
    (row,) = allowed.rows()
    assert row["dirty"] is True and row["commit"] == "abcdef012345" and row["dirty_files"] == ["sb3_offline/x.py"]
    assert store_module.is_dirty(row) and store_module.is_dirty({"commit": "0c42cb0304cd-dirty"})
    assert not store_module.is_dirty({"commit": "0c42cb0304cd", "dirty": False})


def test_report_leaves_out_dirty_rows_unless_reproduced_or_asked(tmp_path, monkeypatch):
    store = ResultStore(tmp_path, "smoke", allow_dirty=True)
    for seed, (commit, dirty) in enumerate([("c1", False), ("c1", False), ("c2", True), ("c2", True)]):
        monkeypatch.setattr(store, "_provenance", {"commit": commit, "dirty": dirty, "machine": {}})
        monkeypatch.setattr(store, "check_clean", lambda: None)
        store.append(_row("TD3BC|lunarlander-continuous-random|alpha=2.5|lr=0.0003|pd=2", seed))
    run_id = lunar_runs("6.3")[0].run_id
    assert Report(store).metric(run_id, "d4rl")[2] == 2
    text = Report(store, draw=False).provenance()
    assert "left out: 2 row(s) of Table 6.3 from the dirty tree `c2`" in text
    assert Report(store, include_dirty=True).metric(run_id, "d4rl")[2] == 4
    evidence = {"table": "6.3", "commit": "c2", "clean_commit": "c2", "row": f"{run_id} seed 2"}
    (store.folder / "reproduced.json").write_text(json.dumps([{**evidence, "max_abs_diff": 3e-6}]))
    assert Report(store).metric(run_id, "d4rl")[2] == 2  # not within 1e-6: still left out
    (store.folder / "reproduced.json").write_text(json.dumps([{**evidence, "max_abs_diff": 0.0}]))
    report = Report(store, draw=False)
    assert report.metric(run_id, "d4rl")[2] == 4 and "reproduced from the clean commit `c2`" in report.provenance()
    (store.folder / "reproduced.json").write_text(json.dumps([{"table": "6.3"}]))
    with pytest.raises(ValueError, match=r"reproduced.json: entry 0 lacks \['clean_commit', 'commit'"):
        Report(store)


def test_pinned_worktree_is_a_clean_checkout_of_the_commit_and_reused(git_repo, tmp_path):
    first = _git(git_repo, "rev-parse", "HEAD")
    (git_repo / "code.py").write_text("x = 3\n")
    _git(git_repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-am", "second")
    tree = pinned.ensure_worktree(first[:7], repo=git_repo, root=tmp_path / "wt")
    assert tree.name == first[:12] and (tree / "code.py").read_text() == "x = 1\n"
    assert tree_state(tree) == (first[:12], [])
    assert pinned.ensure_worktree(first, repo=git_repo, root=tmp_path / "wt") == tree  # reused
    (tree / "code.py").write_text("edited\n")
    with pytest.raises(SystemExit, match="not a clean checkout"):
        pinned.ensure_worktree(first, repo=git_repo, root=tmp_path / "wt")
    with pytest.raises(SystemExit, match="not a commit"):
        pinned.resolve("no-such-ref", repo=git_repo)


def test_pin_passes_the_command_on_without_pin_and_with_absolute_results():
    argv = ["6.3", "--protocol", "converged", "--pin", "HEAD", "--results=rel/dir", "--only", "TD4BC*"]
    assert pinned.strip_options(argv) == ["6.3", "--protocol", "converged", "--only", "TD4BC*"]
    assert pinned.strip_options(["--pin=abc", "6.1", "--results", "x"]) == ["6.1"]


def test_a_pinned_child_refuses_code_imported_from_outside_its_worktree(tmp_path, monkeypatch):
    monkeypatch.setenv(pinned.PINNED_ENV, str(tmp_path))
    with pytest.raises(SystemExit, match=r"imported from .*, not from the worktree"):
        pinned.check_pinned_imports()
    monkeypatch.setenv(pinned.PINNED_ENV, str(REPO))
    pinned.check_pinned_imports()  # this checkout is where the packages come from


def test_reproduction_compares_every_number_of_metrics_and_curves_but_no_timing():
    from benchmarks.thesis.reproduce import row_difference

    stored = {"metrics": {"d4rl": 1.0, "n": 5}, "curves": {"eval": [{"step": 5, "d4rl": 2.0}]}, "train_seconds": 3}
    same = {**json.loads(json.dumps(stored)), "train_seconds": 99, "wall_seconds": 1}
    assert row_difference(stored, same) == (0.0, 4, "")
    moved = json.loads(json.dumps(stored))
    moved["curves"]["eval"][0]["d4rl"] = 2.0 + 3e-6
    diff, n, where = row_difference(stored, moved)
    assert diff == pytest.approx(3e-6) and where == "curves.eval[0].d4rl"
    shorter = json.loads(json.dumps(stored))
    shorter["curves"]["eval"] = []
    assert row_difference(stored, shorter)[0] == float("inf")
    nan = {"metrics": {"x": float("nan")}, "curves": {}}
    assert row_difference(nan, nan)[0] == 0.0 and row_difference(nan, {"metrics": {"x": 1.0}})[0] == float("inf")


def test_reproduction_reruns_one_row_per_dirty_table_and_commit_with_its_whole_batch(tmp_path):
    from benchmarks.thesis.reproduce import dirty_groups, rerun_command, target

    lunar_row = {"table": "6.3", "kind": "lunar", "commit": "abc-dirty", "run_id": "TD4BC|x|lr=3", "seed": 2}
    rows = [
        {**lunar_row, "seed": 4, "batch_seeds": [0, 1, 2, 3, 4]},
        {**lunar_row, "batch_seeds": [0, 1, 2, 3, 4]},
        {"table": "6.6", "kind": "hvac", "commit": "abc-dirty", "run_id": "baseline|pi-const|zone=E", "seed": 0},
        {"table": "6.6", "kind": "hvac", "commit": "abc-dirty", "run_id": "TD4BC|hvac-E|steps=10000", "seed": 1},
        {"table": "6.6", "kind": "hvac", "commit": "abc", "dirty": False, "run_id": "TD4BC|h|steps=1", "seed": 0},
    ]
    groups = dirty_groups(rows)
    assert sorted(groups) == [("6.3", "abc-dirty"), ("6.6", "abc-dirty")]
    assert target(groups[("6.3", "abc-dirty")])["seed"] == 2
    assert target(groups[("6.6", "abc-dirty")])["run_id"] == "TD4BC|hvac-E|steps=10000"  # training, not a baseline
    cmd = rerun_command(target(groups[("6.3", "abc-dirty")]), "quick", tmp_path)
    assert cmd[cmd.index("--seeds") + 1 : cmd.index("--only")] == ["0", "1", "2", "3", "4"]


# ---------------------------------------------------------------------------- many workers on one PostgreSQL plan
# the runner's CLI as above, pausing 4 s after an offline run's checkpoint at step 100: the moment a worker is killed
PAUSING_CLI = CLI.replace(
    "from benchmarks.thesis.__main__ import main;",
    "import time; from benchmarks.thesis import engine; "
    "engine.FAULT_HOOK = lambda key, seed, step: time.sleep(4) if step == 100 else None; "
    "from benchmarks.thesis.__main__ import main;",
)


@pytest.mark.slow
def test_three_workers_share_one_postgres_plan_and_a_killed_workers_run_resumes_elsewhere(smoke, tmp_path):
    import optuna

    from benchmarks.thesis import distributed

    sweep = sweep_module()
    require_postgres(sweep, "the distributed runner test")
    results = tmp_path / "r"
    with sweep.PostgresServer(database="thesis") as server:
        args = ["6.6", "--protocol", "smoke", "--results", str(results), "--storage", server.url, "--heartbeat", "1"]
        env = _env(smoke["cache"])
        logs = [open(tmp_path / f"worker{i}.log", "w") for i in range(3)]  # noqa: SIM115 (closed below)
        procs = [
            subprocess.Popen([sys.executable, "-c", PAUSING_CLI, *args], cwd=REPO, env=env, stderr=log, stdout=log)
            for log in logs
        ]
        killed_unit = None
        try:
            deadline = time.monotonic() + 240
            while killed_unit is None and time.monotonic() < deadline:
                time.sleep(0.2)
                with contextlib.suppress(KeyError, ValueError):
                    study = optuna.load_study(study_name="thesis-smoke", storage=server.url)
                    for trial in study.get_trials(states=(optuna.trial.TrialState.RUNNING,)):
                        unit = trial.user_attrs["unit"]
                        folder = results / "smoke" / "checkpoints"
                        pattern = f"TD4BC_hvac-{unit.get('zone')}-*/seed{unit.get('seed')}/state.json"
                        states = list(folder.glob(pattern))
                        if (
                            unit.get("what") == "offline"
                            and states
                            and json.loads(states[0].read_text())["step"] == 100
                        ):
                            pid = int(trial.user_attrs["worker"].rsplit(":", 1)[1])
                            os.kill(pid, signal.SIGKILL)  # mid-run: its rows up to 80 steps are written, 120 not
                            killed_unit = (unit["key"], pid)
                            break
            assert killed_unit is not None, "no worker reached an offline checkpoint to be killed at"
            codes = {p.pid: p.wait(timeout=300) for p in procs}
        finally:
            for p, log in zip(procs, logs, strict=True):
                if p.poll() is None:
                    p.kill()
                log.close()
        assert codes[killed_unit[1]] == -signal.SIGKILL
        assert all(code == 0 for pid, code in codes.items() if pid != killed_unit[1]), [
            (tmp_path / f"worker{i}.log").read_text()[-2000:] for i in range(3)
        ]
        plan = distributed.open_plan(server.url, "thesis-smoke")
        rows = ResultStore(results, "smoke", backend=distributed.OptunaRows(plan)).rows()
        trials = plan.study.get_trials()
    expected = {(u[0], u[2]) for u in table_units("6.6", SMOKE, SMOKE.seeds)}
    keys = [(r["run_id"], r["seed"]) for r in rows]
    assert len(keys) == len(set(keys)) == len(expected) and set(keys) == expected  # none lost, none twice
    of_killed = [t for t in trials if t.user_attrs["unit"]["key"] == killed_unit[0]]
    assert sorted(t.state.name for t in of_killed) == ["COMPLETE", "FAIL"]  # failed by heartbeat, then retried
    assert len(trials) == len({t.user_attrs["unit"]["key"] for t in trials}) + 1  # every other unit ran once
    resumed = [r for r in rows if r.get("resumed_from_step") == 100]
    assert resumed and all(r["run_id"].endswith("steps=120") for r in resumed)
    # the rows equal the single-process run's (the smoke fixture's, made without a server)
    reference = {(r["run_id"], r["seed"]): r for r in _rows(smoke["results"])}
    compared = 0
    for row in rows:
        ref = reference.get((row["run_id"], row["seed"]))
        if ref is None:
            continue
        compared += 1
        assert row["metrics"] == ref["metrics"] and row["curves"]["returns"] == ref["curves"]["returns"]
    assert compared >= len(SMOKE.seeds) * len(SMOKE.hvac_steps) * 2  # every offline milestone, both zones


def test_a_score_still_rising_over_its_final_evaluations_is_marked(tmp_path, monkeypatch):
    store = ResultStore(tmp_path, "smoke", allow_dirty=True)
    monkeypatch.setattr(store, "check_clean", lambda: None)
    rng = np.random.default_rng(0)
    rising, flat = lunar_runs("6.3")[0].run_id, lunar_runs("6.3")[1].run_id
    for seed in range(4):
        for run_id, slope in ((rising, 0.05), (flat, 0.0)):
            evals = [{"step": s, "d4rl": slope * s + rng.normal(0, 0.5)} for s in range(50, 201, 50)]
            store.append({**_row(run_id, seed), "curves": {"eval": evals, "train": []}, "dataset": {"source": "d"}})
    report = Report(store, draw=False)
    assert report.rising(rising) and not report.rising(flat)
    assert "↑" in report.lunar_table("6.3").splitlines()[2]  # TD3-BC's row: its random cell rises
