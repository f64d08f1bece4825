"""Mutation benchmark: how many small, deliberate bugs the tests catch, per module (mutmut 3).

For each module of ``benchmarks/mutation/modules.yml`` this script

1. copies the package, the tests and the configuration into a work folder (so the checkout is never touched
   and each module gets its own narrow test selection: mutmut reads ``[mutmut]`` from ``setup.cfg`` in the
   current folder);
2. writes that folder's ``setup.cfg`` with the repository's ``[mutmut]`` section plus the module's
   ``only_mutate`` and ``pytest_add_cli_args_test_selection``;
3. runs ``mutmut run`` (optionally only the mutants of the listed functions), then ``mutmut results`` and
   ``mutmut show`` for every survivor;
4. scores the module: killed / (mutants - equivalent), where killed counts mutmut's ``killed``, ``timeout``
   and ``caught by type check``, and equivalent mutants (``benchmarks/mutation/equivalent.yml``, each with a
   reason) are left out. ``no tests`` and ``survived`` are misses; ``not checked`` means the run was cut short.

    python benchmarks/mutation/run.py --modules buffers             # one module (buffers: ~15 min, 2 cores)
    python benchmarks/mutation/run.py --out benchmarks/results      # all modules: hours; updates the
                                                                    # committed mutation.json / mutation.md

    python benchmarks/mutation/run.py --modules td3bc --survivors-of benchmarks/results/mutation.json \
        --out benchmarks/results          # rerun only the earlier survivors (valid when only tests changed)
    python benchmarks/mutation/run.py --combine parts/a parts/b --out benchmarks/results   # merge, no run

Results go to a new ``benchmarks/results/runs/<UTC time>/`` folder (git-ignored) unless ``--out`` names a
folder (``mutation.json`` and ``mutation.md`` are written there; modules already in an existing
``mutation.json`` and not run again are kept). Not part of CI.
"""

from __future__ import annotations

import argparse
import configparser
import fnmatch
import hashlib
import importlib.metadata
import json
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import yaml

HERE = Path(__file__).resolve().parent
REPO = HERE.parents[1]
sys.path.insert(0, str(HERE.parent))

from _output import output_folder  # noqa: E402

#: what the work folder needs: the packages, the tests and what the tests read
COPY: tuple[str, ...] = ("sb3_offline", "hvac_gym", "tests", "scripts", "hyperparams", "benchmarks/sweeps")
COPY_FILES: tuple[str, ...] = ("setup.cfg", "pyproject.toml", "README.md")
#: mutmut statuses that count as a kill ("timeout": the mutant made the tests hang, which a test run notices)
KILLED = ("killed", "timeout", "caught by type check")
CLASS_SEPARATOR = "ǁ"  # mutmut 3's separator in mangled method names


def load_modules(path: Path = HERE / "modules.yml") -> dict[str, dict[str, Any]]:
    """The module table; each entry needs ``file`` and ``tests`` (``functions`` optional)."""
    modules = yaml.safe_load(path.read_text())
    if not isinstance(modules, dict):
        raise ValueError(f"{path}: expected a mapping of module keys, got {type(modules).__name__}")
    for key, entry in modules.items():
        if not isinstance(entry, dict) or "file" not in entry or "tests" not in entry:
            raise ValueError(f"{path}: entry {key!r} needs 'file' and 'tests', got {entry!r}")
        if not (REPO / entry["file"]).is_file():
            raise ValueError(f"{path}: entry {key!r}: no file {entry['file']}")
    return modules


def load_equivalent(path: Path = HERE / "equivalent.yml") -> dict[str, dict[str, str]]:
    """``{module key: {mutant name: reason}}``; every excuse needs a non-empty reason."""
    table = yaml.safe_load(path.read_text()) or {}
    for key, excuses in table.items():
        for name, reason in (excuses or {}).items():
            if not str(reason or "").strip():
                raise ValueError(f"{path}: {key}: mutant {name} is excused without a reason")
    return {key: dict(excuses or {}) for key, excuses in table.items()}


def mutant_patterns(entry: dict[str, Any]) -> list[str]:
    """mutmut name globs for the entry's ``functions`` (empty: every mutant of the file)."""
    module = entry["file"].removesuffix(".py").replace("/", ".")
    patterns = []
    for function in entry.get("functions") or []:
        if "." in function:
            cls, method = function.split(".", 1)
            patterns.append(f"{module}.x{CLASS_SEPARATOR}{cls}{CLASS_SEPARATOR}{method}__mutmut_*")
        else:
            patterns.append(f"{module}.x_{function}__mutmut_*")
    return patterns


def write_work_config(work: Path, entry: dict[str, Any]) -> None:
    """``work/setup.cfg``: the repository's, with ``[mutmut]`` narrowed to the entry's file and tests."""
    config = configparser.ConfigParser(interpolation=None)
    config.read(REPO / "setup.cfg")
    if not config.has_section("mutmut"):
        config.add_section("mutmut")
    config.set("mutmut", "only_mutate", entry["file"])
    config.set("mutmut", "pytest_add_cli_args_test_selection", "\n" + "\n".join(entry["tests"]))
    with open(work / "setup.cfg", "w") as f:
        config.write(f)


def prepare_work(work: Path, entry: dict[str, Any]) -> None:
    """A fresh copy of what the tests need in ``work`` (``mutants/`` of an earlier run removed)."""
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "results", ".hypothesis")
    for name in COPY:
        source = REPO / name
        if source.exists():
            shutil.copytree(source, work / name, symlinks=True, ignore=ignore)
    for name in COPY_FILES:
        if (REPO / name).exists():
            shutil.copy2(REPO / name, work / name)
    write_work_config(work, entry)


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # the mutated copy must be imported
    env.update(OMP_NUM_THREADS="1", MKL_NUM_THREADS="1", MPLBACKEND="Agg")
    return env


def parse_results(text: str) -> dict[str, str]:
    """``mutmut results --all true`` output (``    name: status`` lines) -> ``{name: status}``."""
    results = {}
    for line in text.splitlines():
        match = re.match(r"^\s+(\S+__mutmut_\d+): (.+)$", line)
        if match:
            results[match.group(1)] = match.group(2).strip()
    return results


def score(results: dict[str, str], equivalent: dict[str, str]) -> dict[str, Any]:
    """Per-module figures from ``{name: status}``; equivalent mutants are reported but not scored."""
    scored = {name: status for name, status in results.items() if name not in equivalent}
    killed = sorted(name for name, status in scored.items() if status in KILLED)
    unchecked = sorted(name for name, status in scored.items() if status == "not checked")
    missed = sorted(name for name in scored if name not in killed and name not in unchecked)
    total = len(scored) - len(unchecked)
    counts: dict[str, int] = {}
    for status in results.values():
        counts[status] = counts.get(status, 0) + 1
    return {
        "mutants": len(results),
        "equivalent": sorted(name for name in results if name in equivalent),
        "scored": total,
        "killed": len(killed),
        "score": (len(killed) / total) if total else None,
        "status_counts": dict(sorted(counts.items())),
        "survivors": {name: scored[name] for name in missed},
        "not_checked": unchecked,
        "stale_excuses": sorted(set(equivalent) - set(results)),
        "statuses": dict(sorted(results.items())),
    }


def source_digest(path: Path) -> str:
    """SHA-256 of the mutated file: mutant names are only comparable between runs on the same source."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


def known_statuses(entry: dict[str, Any]) -> dict[str, str]:
    """``{name: status}`` of an earlier module entry, as far as the entry tells.

    Entries written since ``statuses`` was added carry every mutant's status. Older ones list only the
    survivors, the not-checked and the equivalent names besides the total: the names of their killed mutants
    are not recorded, so :func:`merge_rerun` infers them (every mutant not listed was killed).

    :param entry: one ``modules`` entry of a ``mutation.json``
    """
    if "statuses" in entry:
        return dict(entry["statuses"])
    statuses = dict(entry.get("survivors") or {})
    statuses.update({name: "not checked" for name in entry.get("not_checked") or []})
    return statuses


def rerun_names(entry: dict[str, Any]) -> list[str]:
    """The mutants of an earlier entry that a ``--survivors-of`` run checks again: its survivors (``survived``,
    ``no tests``, ...) and its ``not checked``; killed ones stay killed, excused ones keep their status.

    :param entry: one ``modules`` entry of a ``mutation.json``
    """
    names = set(entry.get("survivors") or {}) | set(entry.get("not_checked") or [])
    if "statuses" not in entry:  # older format: an excused mutant's status is not recorded, check it again
        names |= set(entry.get("equivalent") or [])
    return sorted(names)


def merge_rerun(entry: dict[str, Any], rerun: dict[str, str], checked: list[str]) -> dict[str, str]:
    """All statuses after a ``--survivors-of`` run: the rerun's for the rechecked mutants, the earlier
    entry's for the others (a mutant killed before stays killed: added tests cannot un-kill it).

    :param entry: the earlier ``modules`` entry (with or without ``statuses``)
    :param rerun: ``{name: status}`` of the new run, for every mutant of the file (the ones not rechecked are
        ``not checked`` there)
    :param checked: the names the new run rechecked (:func:`rerun_names`)
    :raises ValueError: when the mutants differ from the earlier entry's (the source changed: run in full)
    """
    before = known_statuses(entry)
    names = set(rerun)
    if "statuses" in entry:
        if names != set(before):
            extra, gone = sorted(names - set(before)), sorted(set(before) - names)
            raise ValueError(
                f"{entry.get('file')}: the mutants differ from the earlier run's (new {extra[:3]}..., gone "
                f"{gone[:3]}...): the source changed, run the module in full"
            )
    elif len(names) != entry.get("mutants") or not set(before) <= names:
        raise ValueError(
            f"{entry.get('file')}: {len(names)} mutants now, {entry.get('mutants')} in the earlier run (or its "
            "survivors are gone): the source changed, run the module in full"
        )
    missing = sorted(set(checked) - names)
    if missing:
        raise ValueError(f"{entry.get('file')}: rechecked mutants {missing[:3]} are not mutants of the file")
    merged = {}
    for name in sorted(names):
        if name in checked:
            merged[name] = rerun[name]
        else:
            merged[name] = before.get(name, "killed")  # older format: not listed means killed
    return merged


def combine_reports(reports: list[tuple[str, dict[str, Any]]]) -> tuple[dict[str, Any], list[str]]:
    """Merge the ``modules`` of several ``mutation.json`` reports; a later report's entry replaces an earlier
    one's for the same module. Returns the merged report and one note per replaced entry.

    :param reports: ``(label, report)`` pairs in order (label: where the report came from, for the notes)
    :raises ValueError: when a report has no ``modules`` mapping
    """
    merged: dict[str, Any] = {"modules": {}}
    source: dict[str, str] = {}
    notes = []
    versions = []
    for label, report in reports:
        modules = report.get("modules") if isinstance(report, dict) else None
        if not isinstance(modules, dict):
            raise ValueError(f"{label}: expected a mutation report with a 'modules' mapping")
        if report.get("mutmut") and report["mutmut"] not in versions:
            versions.append(report["mutmut"])
        for key, entry in modules.items():
            if key in merged["modules"]:
                notes.append(f"{key}: the entry of {label} replaces the one of {source[key]}")
            merged["modules"][key] = entry
            source[key] = label
    merged["mutmut"] = ", ".join(versions) if versions else None
    merged["combined_from"] = dict(source)
    return merged, notes


def run_module(
    key: str,
    entry: dict[str, Any],
    work: Path,
    max_children: int,
    timeout_s: float | None,
    previous: dict[str, Any] | None = None,
) -> dict:
    """Run mutmut on one module in ``work``; returns its scored result (with diffs of the survivors).

    :param key: module key of ``modules.yml``
    :param entry: its entry
    :param work: the work folder (recreated)
    :param max_children: parallel mutant runs
    :param timeout_s: wall-clock cap (what was checked by then is scored)
    :param previous: an earlier result of this module (``--survivors-of``): only its survivors and not-checked
        mutants are run again and merged with its other statuses (:func:`merge_rerun`)
    """
    digest = source_digest(REPO / entry["file"])
    if previous is not None and previous.get("source_sha256") not in (None, digest):
        raise ValueError(f"[{key}] {entry['file']} changed since the earlier run: run the module in full")
    prepare_work(work, entry)
    patterns = mutant_patterns(entry)
    checked: list[str] = []
    if previous is not None:
        checked = rerun_names(previous)
        if patterns:
            checked = [n for n in checked if any(fnmatch.fnmatch(n, p) for p in patterns)]
    if previous is not None and not checked:  # nothing to check again: the earlier result stands
        print(f"[{key}] nothing to check again: the earlier result stands", flush=True)
        return {**previous, "survivors_of": {"rechecked": 0, "seconds_before": previous.get("seconds")}}
    arguments = checked if previous is not None else patterns  # mutmut 3 takes exact names too
    command = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *arguments]
    shown = " ".join(command[2:6]) + (f" <{len(checked)} mutants again>" if previous is not None else "")
    print(f"[{key}] {entry['file']}: {shown} {' '.join(patterns)} (tests: {' '.join(entry['tests'])})", flush=True)
    start = time.perf_counter()
    log_path = work / "mutmut-run.log"
    with open(log_path, "w") as log:
        try:
            done = subprocess.run(command, cwd=work, env=_env(), stdout=log, stderr=subprocess.STDOUT,
                                  timeout=timeout_s, check=False)  # fmt: skip
            returncode: int | None = done.returncode
        except subprocess.TimeoutExpired:
            returncode = None  # what was checked so far is still scored; the rest is "not checked"
    seconds = time.perf_counter() - start
    listed = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=_env(),
                            capture_output=True, text=True, check=False)  # fmt: skip
    results = parse_results(listed.stdout)
    if patterns:
        results = {n: s for n, s in results.items() if any(fnmatch.fnmatch(n, p) for p in patterns)}
    if previous is not None and results:
        results = merge_rerun(previous, results, checked)
    result = score(results, load_equivalent().get(key, {}))
    diffs = {}
    for name in result["survivors"]:
        shown = subprocess.run([sys.executable, "-m", "mutmut", "show", name], cwd=work, env=_env(),
                               capture_output=True, text=True, check=False)  # fmt: skip
        diffs[name] = "\n".join(line for line in shown.stdout.splitlines() if line.startswith(("+", "-", "@@")))
    result.update(
        file=entry["file"],
        functions=entry.get("functions"),
        tests=entry["tests"],
        seconds=round(seconds, 1),
        mutmut_returncode=returncode,
        survivor_diffs=diffs,
        log=str(log_path),
        source_sha256=digest,
    )
    if previous is not None:
        result["survivors_of"] = {"rechecked": len(checked), "seconds_before": previous.get("seconds")}
    if not results:
        tail = log_path.read_text()[-3000:]
        raise RuntimeError(f"[{key}] mutmut produced no results (exit {returncode}); end of {log_path}:\n{tail}")
    pct = "n/a" if result["score"] is None else f"{100 * result['score']:.1f} %"
    print(f"[{key}] {result['killed']}/{result['scored']} killed ({pct}) in {seconds:.0f} s", flush=True)
    return result


def markdown(report: dict[str, Any]) -> str:
    """The per-module table and the survivors (with their diffs)."""
    lines = [
        "# Mutation score (mutmut)",
        "",
        "Generated by `python benchmarks/mutation/run.py`; see docs/mutation.md.",
        "",
        "| module | file | killed / scored | score | equivalent | survivors | not checked | time (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for key, r in report["modules"].items():
        pct = "n/a" if r["score"] is None else f"{100 * r['score']:.1f} %"
        lines.append(
            f"| {key} | `{r['file']}` | {r['killed']} / {r['scored']} | {pct} | {len(r['equivalent'])} | "
            f"{len(r['survivors'])} | {len(r['not_checked'])} | {r['seconds']} |"
        )
    for key, r in report["modules"].items():
        if not r["survivors"]:
            continue
        lines += ["", f"## Survivors: {key}", ""]
        for name, status in r["survivors"].items():
            lines += [f"* `{name}` ({status})", "", "  ```diff"]
            lines += [f"  {line}" for line in r["survivor_diffs"].get(name, "").splitlines()] + ["  ```"]
    return "\n".join(lines) + "\n"


def load_report(path: str | Path) -> dict[str, Any]:
    """A ``mutation.json`` (``path`` itself, or ``path/mutation.json`` for a folder).

    :raises FileNotFoundError: when there is none
    :raises ValueError: when it is not a report with a ``modules`` mapping
    """
    path = Path(path)
    if path.is_dir():
        path = path / "mutation.json"
    if not path.is_file():
        raise FileNotFoundError(f"no mutation report {path}")
    report = json.loads(path.read_text())
    if not isinstance(report, dict) or not isinstance(report.get("modules"), dict):
        raise ValueError(f"{path}: expected a mutation report with a 'modules' mapping")
    return report


def write_report(out: Path, report: dict[str, Any]) -> None:
    """``out/mutation.json`` and ``out/mutation.md``, each written to a temporary file first and then renamed
    (never a half-written report)."""
    for name, text in (("mutation.json", json.dumps(report, indent=1) + "\n"), ("mutation.md", markdown(report))):
        partial = out / f".{name}.partial"
        partial.write_text(text)
        partial.replace(out / name)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modules", nargs="+", default=None, help="module keys of modules.yml (default: all)")
    parser.add_argument("--max-children", type=int, default=os.cpu_count() or 2, help="parallel mutant runs")
    parser.add_argument("--timeout-s", type=float, default=None, help="wall-clock cap per module")
    parser.add_argument("--out", default=None, help="folder for mutation.json/.md (default: a new run folder)")
    parser.add_argument("--survivors-of", default=None, metavar="PATH",
                        help="an earlier mutation.json (or its folder): check only its survivors and not-checked "
                             "mutants again and merge (valid only if the mutated source is unchanged)")  # fmt: skip
    parser.add_argument("--combine", nargs="+", default=None, metavar="DIR",
                        help="merge the module entries of these mutation.json files (or folders) into --out; "
                             "no mutmut run (a later one's entry replaces an earlier one's)")  # fmt: skip
    args = parser.parse_args(argv)
    if args.combine is not None:
        if args.out is None:
            parser.error("--combine needs --out")
        if args.survivors_of is not None or args.modules is not None:
            parser.error("--combine runs nothing: it takes no --modules or --survivors-of")
        combined, notes = combine_reports([(str(path), load_report(path)) for path in args.combine])
        for note in notes:
            print(note)
        out = output_folder(args.out)
        write_report(out, combined)
        print(f"wrote {out / 'mutation.json'} and {out / 'mutation.md'} ({len(combined['modules'])} modules)")
        return 0
    modules = load_modules()
    keys = args.modules or list(modules)
    unknown = [k for k in keys if k not in modules]
    if unknown:
        parser.error(f"unknown module keys {unknown}; modules.yml has {list(modules)}")
    earlier: dict[str, Any] = {}
    if args.survivors_of is not None:
        earlier = load_report(args.survivors_of)["modules"]
        absent = [k for k in keys if k not in earlier]
        if absent:
            parser.error(f"--survivors-of {args.survivors_of} has no entry for {absent}: run them in full")
    out = output_folder(args.out)
    report_path = out / "mutation.json"
    version = importlib.metadata.version("mutmut")  # raises PackageNotFoundError when not installed
    work_root = out / "work" if args.out is None else Path(os.environ.get("TMPDIR", "/tmp")) / "sb3_offline_mutation"
    for key in keys:
        result = run_module(
            key, modules[key], work_root / key, args.max_children, args.timeout_s, previous=earlier.get(key)
        )
        if args.survivors_of is not None:
            result["survivors_of"]["path"] = args.survivors_of
        # read again just before writing: another run into the same --out may have added its modules meanwhile
        report = load_report(report_path) if report_path.exists() else {"modules": {}}
        report["mutmut"] = version
        report["modules"][key] = result
        write_report(out, report)
    print(f"wrote {report_path} and {out / 'mutation.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
