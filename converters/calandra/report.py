"""Completeness of a Calandra download: what the files held, against the published totals."""

from __future__ import annotations


def completeness(extras: dict[str, dict], published: dict[str, dict], totals: dict[str, int]) -> dict:
    """Counts of every readable grasp (whatever the split) per object and in total.

    ``extras``: each file's facts from the conversion (``readable``, ``objects`` = {name:
    [grasps, successes]}); ``published``: per-object counts; ``totals``: the published totals."""
    counts = [(name, g, s) for facts in extras.values()
              for name, (g, s) in facts.get("objects", {}).items()]
    files = sum(bool(f.get("readable")) for f in extras.values())
    return _verdict(files, counts, published, totals)


def merge_completeness(reports: list[dict], published: dict[str, dict]) -> dict:
    """One completeness report from those of job-array parts (disjoint sets of files)."""
    counts = [(name, c["grasps"], c["successes"]) for r in reports
              for name, c in r["per_object"].items()]
    files = sum(r["found"]["files"] for r in reports)
    return _verdict(files, counts, published, reports[0]["published"])


def _verdict(files: int, counts: list[tuple[str, int, int]], published: dict[str, dict],
             totals: dict[str, int]) -> dict:
    """The report from ``(object, grasps, successes)`` counts, summed per object."""
    per_object: dict[str, dict] = {}
    for name, g, s in counts:
        c = per_object.setdefault(name, {"grasps": 0, "successes": 0})
        c["grasps"] += g
        c["successes"] += s
    per_object = dict(sorted(per_object.items()))
    found = {"files": files, "grasps": sum(c["grasps"] for c in per_object.values()),
             "successes": sum(c["successes"] for c in per_object.values()),
             "objects": len(per_object)}
    differs = sorted(name for name in set(published) | set(per_object)
                     if [per_object.get(name, {}).get(k, 0) for k in ("grasps", "successes")]
                     != [published.get(name, {}).get(k, 0) for k in ("grasps", "successes")])
    return {"found": found, "published": dict(totals), "per_object": per_object,
            "objects_differing": differs,
            "looks_complete": all(found[k] >= totals[k] for k in totals) and not differs}


def report_lines(report: dict, published: dict[str, dict], part: str | None = None) -> list[str]:
    """The end-of-run completeness report, one line per object and a verdict."""
    found, totals = report["found"], report["published"]
    lines = ["completeness (every readable grasp, in or outside the split):",
             f"  {'object':<48} {'grasps':>7} {'successes':>9}   published"]
    for name, c in report["per_object"].items():
        pub = published.get(name)
        ref = f"{pub['grasps']:,} / {pub['successes']:,}" if pub else "not a published object"
        lines.append(f"  {name:<48} {c['grasps']:>7,} {c['successes']:>9,}   {ref}")
    lines.append(f"  {'total':<48} {found['grasps']:>7,} {found['successes']:>9,}   "
                 f"{totals['grasps']:,} / {totals['successes']:,}")
    summary = (f"{found['files']} of {totals['files']} files, {found['grasps']:,} of "
               f"{totals['grasps']:,} grasps, {found['successes']:,} of {totals['successes']:,} "
               f"successes, {found['objects']} of {totals['objects']} objects")
    differing = report["objects_differing"]
    if report["looks_complete"]:
        lines.append(f"the download is complete: {summary}, per-object counts as published")
    elif all(found[k] >= totals[k] for k in totals):
        lines.append(f"the totals are complete ({summary}) but {len(differing)} objects differ "
                     f"from their published counts: {', '.join(differing[:10])}")
    else:
        scope = f" (this run converts part {part} only)" if part else ""
        lines.append(f"the download looks incomplete{scope}: {summary} (expected for synthetic "
                     "data or a partial download)")
    return lines
