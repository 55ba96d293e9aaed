"""A small conversion through the converter engine itself (stage, then write_dataset), for the
engine's tests and those of the writers' lock and the commit protocol."""

from __future__ import annotations

from mvitac.converters.engine import select_part, stage, unit_reports, write_dataset
from mvitac.converters.reporter import Reporter
from mvitac.shards import new_manifest
from shard_helpers import convert_video

JOBS = [(f"2022010{i}_000000", (f"2022010{i}_000000", 5, i, {2} if i == 1 else set()))
        for i in range(5)]


def convert(out, opts, jobs=JOBS):
    dataset_dir = out / "tag"
    units = select_part([name for name, _ in jobs], opts.num_parts, opts.part)
    mine = [j for j in jobs if j[0] in units]
    store = stage(dataset_dir, mine, convert_video, opts=opts, desc="test", unit="frames",
                  reporter=Reporter(echo=print))
    skips, _ = unit_reports(store, units, opts.strict)
    manifest = new_manifest("tag", options=opts.output_options(), sources=[],
                            fields=["json", "tactile.jpg", "vision.jpg"], labels={})
    manifest["skipped"] = skips.to_json()
    half = [u for u in units if int(u[7]) % 2 == 0]
    splits = {"train": [(u, k, u) for u in half for k in store.keys(u)],
              "test": [(u, k, u) for u in units if u not in half for k in store.keys(u)]}
    return write_dataset(dataset_dir, store, manifest=manifest, opts=opts,
                         split_sets={"by_video": {"disjoint": [["train", "test"]], "splits": splits}})


def hashes(manifest):
    """Shard name -> sha256 of a (typed) manifest."""
    return {s.name: s.sha256 for _, _, info in manifest.splits() for s in info.shards}
