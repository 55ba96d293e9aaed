"""For each of our report rows: does it reproduce the ordering the paper shows?

The paper's Table I ranks MViTac above SSVTP (the inter-modal-only InfoNCE objective) in every
cell, and tactile+vision above tactile for MViTac in every cell. It publishes no intra-only and no
random-init row, but argues that the combination beats each term alone; a row with no published
counterpart is checked against that argument and said so.
"""

from __future__ import annotations

from . import provenance

ABLATIONS = {
    "inter-modal only (SSVTP-style)": "the paper: MViTac above SSVTP (inter-modal InfoNCE) in all "
                                      "six Table I cells",
    "intra-modal only": "the paper publishes no intra-only row; it argues that MViTac's "
                        "combination beats each term alone",
    "random init": "the paper has no random-init row; pre-training should beat it",
    "ImageNet": "the paper has no ImageNet-only row; pre-training should beat it",
}

PUBLISHED = {"inter-modal only (SSVTP-style)"}  # rows with a published counterpart


def _comparable(row: dict, other: dict) -> bool:
    """Same modality and provenance except the objective, init and steps (the method)."""
    skip = {"objective", "init", "steps", "pretrain_seed", "pretrain_splits"}
    fields = [f for f in provenance.FIELDS if f not in skip]
    return row["modality"] == other["modality"] and all(
        row["provenance"].get(f) == other["provenance"].get(f) for f in fields)


def _above(upper: dict, lower: dict, tasks) -> tuple[int, int]:
    """(cells where ``upper`` > ``lower``, cells both rows have)."""
    pairs = [(upper["cells"][t], lower["cells"][t]) for t in tasks
             if upper["cells"].get(t) and lower["cells"].get(t)]
    return sum(u["mean"] > low["mean"] for u, low in pairs), len(pairs)


def _verdict(wins: int, total: int, published: bool = True) -> str:
    """"reproduced" against a published ordering, "holds" against the paper's argument only."""
    if total == 0:
        return "no cell to compare"
    yes, no = ("reproduced", "NOT reproduced") if published else ("holds", "does NOT hold")
    return (yes if wins == total else no) + f" ({wins} of {total} cells)"


def note(row: dict, rows: list[dict], tasks, table: str = "table1") -> str | None:
    """One sentence on ``row``'s ordering against the paper (None when there is nothing to say).
    The published orderings are Table I's; in Table II they are the paper's argument only."""
    ours = [r for r in rows if r["kind"] == "ours"]
    method = row["objective_method"]
    if method == "MViTac":
        if row["modality"] != "tactile+vision":
            return None
        touch = [r for r in ours if r["objective_method"] == "MViTac"
                 and r["modality"] == "tactile" and r["provenance"] == row["provenance"]]
        if not touch or not touch[0]["paper"] or not row["paper"]:
            return None  # the paper publishes both modalities for MViTac in Table I only
        wins, total = _above(row, touch[0], tasks)
        return ("the paper: tactile+vision above tactile for MViTac in every cell; ours: "
                + _verdict(wins, total))
    if method not in ABLATIONS:
        return None
    mvitac = [r for r in ours if r["objective_method"] == "MViTac" and _comparable(row, r)]
    if not mvitac:
        return ABLATIONS[method] + "; no comparable MViTac row here"
    wins, total = _above(mvitac[0], row, tasks)
    published = method in PUBLISHED and table == "table1"
    claim = ABLATIONS[method]
    if method in PUBLISHED and not published:
        claim = "the paper has no SSVTP grasp number (its Table I ranks MViTac above SSVTP)"
    return f"{claim}; ours, MViTac above this row: {_verdict(wins, total, published)}"
