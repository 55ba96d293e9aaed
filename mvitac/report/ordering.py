"""For each of our report rows: does it reproduce the ordering the paper shows?

The paper's Table I ranks MViTac above SSVTP (the inter-modal-only InfoNCE objective) in every
cell, and tactile+vision above tactile for MViTac in every cell. It publishes no intra-only and no
random-init row, but argues that the combination beats each term alone; a row with no published
counterpart is checked against that argument and said so. Each check is the paired claim of
``mvitac.report.claims`` cell by cell: "reproduced" (or "holds") only where it holds in every cell.
"""

from __future__ import annotations

from .claims import comparable, tally
from .seeds import HOLDS, paired

ABLATIONS = {
    "inter-modal only (SSVTP-style)": "the paper: MViTac above SSVTP (inter-modal InfoNCE) in all "
                                      "six Table I cells",
    "intra-modal only": "the paper publishes no intra-only row; it argues that MViTac's "
                        "combination beats each term alone",
    "random init": "the paper has no random-init row; pre-training should beat it",
    "ImageNet": "the paper has no ImageNet-only row; pre-training should beat it",
}

PUBLISHED = {"inter-modal only (SSVTP-style)"}  # rows with a published counterpart


def _verdict(row: dict, other: dict, tasks, published: bool = True) -> str:
    """How the paired claim "``row`` above ``other``" fares in every cell both rows have:
    "reproduced" (against a published ordering) / "holds" (the paper's argument only) when it
    holds in every cell, else the tally of holds / not shown / reversed."""
    found = [c for c in (paired(row["cells"].get(t), other["cells"].get(t)) for t in tasks) if c]
    if not found:
        return "no cell to compare"
    text = tally(found)
    if all(c["verdict"] == HOLDS for c in found):
        return ("reproduced" if published else "holds") + f": {text}"
    return ("NOT reproduced" if published else "not shown to hold") + f": {text}"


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
        return ("the paper: tactile+vision above tactile for MViTac in every cell; ours: "
                + _verdict(row, touch[0], tasks))
    if method not in ABLATIONS:
        return None
    mvitac = [r for r in ours if r["objective_method"] == "MViTac" and comparable(row, r)]
    if not mvitac:
        return ABLATIONS[method] + "; no comparable MViTac row here"
    published = method in PUBLISHED and table == "table1"
    claim = ABLATIONS[method]
    if method in PUBLISHED and not published:
        claim = "the paper has no SSVTP grasp number (its Table I ranks MViTac above SSVTP)"
    return f"{claim}; ours, MViTac above this row: {_verdict(mvitac[0], row, tasks, published)}"
