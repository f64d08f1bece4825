"""Does a bare machine regenerate the cached LunarLander datasets transition for transition?

A ``train_many`` checkpoint of the thesis protocol pins its dataset by the sha256 of its transitions
(``OfflineDataset.fingerprint``), and every session starts on a new machine that regenerates the datasets
from the behaviour agents shipped with the package. This collects the chosen members again, into a temporary
folder, from the *shipped* agents (``sb3_offline_lunarlander/behaviour_agents/``) with the cached dataset's own
collection settings, and compares the fingerprints. One member takes 2-5 minutes on one core.

    python benchmarks/lunarlander/check_regeneration.py discrete:expert continuous:expert \\
        --out benchmarks/lunarlander/results/regeneration.json

Prints one line per member and appends ``{"variant", "member", "cached", "regenerated", "same", ...}`` to
``--out``; exits 1 when any member differs.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from sb3_offline.common.atomic import atomic_write_text
from sb3_offline.datasets import as_dataset
from sb3_offline.datasets.registry import dataset_path
from sb3_offline_lunarlander.agents import install_shipped_agents
from sb3_offline_lunarlander.collection import MEMBERS, SEED_OFFSETS, collect_member, member_id


def check(variant: str, member: str) -> dict:
    """Regenerate ``member`` of ``variant`` from the shipped agents; its fingerprint next to the cached one's."""
    cached = as_dataset(dataset_path(member_id(variant, member), quick=False))
    collection = cached.metadata["collection"]
    with tempfile.TemporaryDirectory() as tmp:
        if member != "random" and not install_shipped_agents(variant, Path(tmp) / "agents", seed=0):
            raise SystemExit(f"no shipped {variant} agents in the package: run make_datasets.py --ship first")
        t0 = time.time()
        again = collect_member(
            variant,
            member,
            tmp,
            n_transitions=collection["n_transitions"],
            seed=collection["seed"] - SEED_OFFSETS[member],
            quick=collection["quick"],
            exploration=collection["exploration"],
            n_envs=collection["n_envs"],
            progress_bar=False,
        )
        seconds = time.time() - t0
    record = {"variant": variant, "member": member, "collection": collection}
    record.update(cached=cached.fingerprint(), regenerated=again.fingerprint(), seconds=round(seconds, 1))
    record["same"] = record["cached"] == record["regenerated"]
    return record


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    members = ", ".join(MEMBERS)
    p.add_argument("members", nargs="+", help=f"VARIANT:MEMBER, e.g. discrete:expert (members: {members})")
    p.add_argument("--out", type=Path, default=None, help="JSON list the records are appended to")
    args = p.parse_args(argv)
    records = []
    for spec in args.members:
        variant, _, member = spec.partition(":")
        if member not in MEMBERS:
            p.error(f"{spec!r}: member must be one of {MEMBERS}")
        record = check(variant, member)
        print(
            f"{variant} {member}: {'same' if record['same'] else 'DIFFERENT'} transitions "
            f"(cached {record['cached'][:12]}, regenerated {record['regenerated'][:12]}, {record['seconds']} s)",
            flush=True,
        )
        records.append(record)
        if args.out is not None:
            previous = json.loads(args.out.read_text()) if args.out.exists() else []
            atomic_write_text(args.out, json.dumps([*previous, record], indent=2))
    return 0 if all(r["same"] for r in records) else 1


if __name__ == "__main__":
    sys.exit(main())
