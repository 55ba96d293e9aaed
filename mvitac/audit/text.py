"""The audit as text, one block per dataset split set and per list folder."""

from __future__ import annotations


def _distance(d: dict | None) -> str:
    if not d:
        return ""
    if not d.get("in_videos_with_training_frames"):
        return "; no test frame's video has training frames"
    return (f"; {d['in_videos_with_training_frames']:,} of {d['test_frames']:,} test frames are in a "
            f"video with training frames: nearest training frame of the same video "
            f"{d['min']}–{d['max']} frames away (median {d['median']:g}); within 1 frame: "
            f"{d['within_1']:,}, within 30 (1 s at 30 fps): {d['within_30']:,}")


def _pair(pair: dict) -> str:
    groups = pair["shared_group_count"]
    shown = ", ".join(pair["shared_groups"][:3]) + (", ..." if groups > 3 else "")
    text = (f"  {pair['train']} ({pair['train_count']:,}) vs {pair['test']} ({pair['test_count']:,}): "
            f"shared groups {groups} of {pair['test_groups']} test groups"
            + (f" ({shown})" if groups else ""))
    text += (f"; near-duplicates {pair['near_duplicates']:,} "
             f"({100 * pair['near_duplicate_fraction']:.1f} % of test)")
    if "nearest_hamming" in pair:
        text += f", nearest Hamming distance median {pair['nearest_hamming']['median']:g} bits"
    return text + _distance(pair.get("frame_distance"))


def _list_pair(name: str, pair: dict) -> str:
    groups = pair["shared_group_count"]
    text = (f"  {name}: {pair['train']} ({pair['train_lines']:,} lines, {pair['train_videos']} "
            f"videos) vs {pair['test']} ({pair['test_lines']:,} lines, {pair['test_videos']} "
            f"videos): shared videos {groups} of {pair['test_videos']}; frames listed in both "
            f"{pair['frames_listed_in_both']:,}")
    if pair["unparsed_lines"]:
        text += f"; {pair['unparsed_lines']} lines not understood"
    return text + _distance(pair["frame_distance"])


def format_audit(audit: dict) -> str:
    lines = [f"near-duplicate: {audit['hash']}, Hamming distance ≤ "
             f"{audit['near_duplicate_threshold_bits']} bits"]
    for data in audit["datasets"]:
        for name, info in data["split_sets"].items():
            lines.append(f"{data['dir']} · {name}:")
            lines += [_pair(p) for p in info["pairs"]]
            if "phases" in info:
                lines.append("  phases: " + "; ".join(
                    f"{s} {', '.join(f'{p} {n:,}' for p, n in c.items())}"
                    for s, c in info["phases"].items()))
            lines += [f"  WARNING {w}" for w in info["warnings"]]
    for folder in audit["lists"]:
        lines.append(f"{folder['dir']} (split files):")
        lines += [_list_pair(name, pair) for name, pair in folder["pairs"].items()]
    return "\n".join(lines)
