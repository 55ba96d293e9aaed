"""The published Calandra splits (``splits/calandra/*.json``) as the converter uses them."""

from __future__ import annotations

from dataclasses import dataclass

from mvitac.shards.published_splits import load_split

SPLIT_NAMES = ("mvitac-40", "objects")
ALL_OBJECTS = "objects"  # the split that lists every object of the dataset


@dataclass(frozen=True)
class CalandraSplit:
    name: str
    split_of: dict[str, str]  # object name -> "train" / "test"
    splits: tuple[str, ...]  # split names in file order ("train", "test")

    def phase_split(self, split: str, phase: str) -> str:
        """Shard split name of one split and phase: ``train_during``."""
        return f"{split}_{phase}"

    def disjoint_pairs(self, phases) -> list[list[str]]:
        """Every (train phase, test phase) pair: no object may be on both sides, in any phase."""
        return [[self.phase_split(a, pa), self.phase_split(b, pb)]
                for i, a in enumerate(self.splits) for b in self.splits[i + 1:]
                for pa in phases for pb in phases]


def load_calandra_split(name: str) -> CalandraSplit:
    if name not in SPLIT_NAMES:
        raise ValueError(f"unknown Calandra split {name!r}; choose from {', '.join(SPLIT_NAMES)}")
    data = load_split(f"calandra/{name}.json")
    split_of = {obj: split for split, names in data["splits"].items() for obj in names}
    return CalandraSplit(name, split_of, tuple(data["splits"]))


def published_objects() -> dict[str, dict]:
    """Every object of the dataset with its published counts: ``{name: {"grasps", "successes",
    "failures", "split", "single_outcome"}}`` (from ``objects.json``)."""
    return load_split(f"calandra/{ALL_OBJECTS}.json")["objects"]


def published_totals() -> dict[str, int]:
    """The complete download: 38 files, 9,296 grasps, 5,969 successes, 105 objects."""
    objects = published_objects()
    return {"files": 38, "grasps": sum(o["grasps"] for o in objects.values()),
            "successes": sum(o["successes"] for o in objects.values()), "objects": len(objects)}
