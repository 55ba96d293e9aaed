"""Touch-and-Go label files: the category reference, label.txt and the official split files.

All of them are text the authors wrote by hand or by script, so parsing is tolerant where the real
files are sloppy (typos, trailing spaces, comments, CRLF) and strict where a wrong guess would give
wrong labels (a line that does not match the format is reported, never guessed).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from mvitac.shards.schema import TAG_SOFT_MATERIALS

INCONCLUSIVE = -1

# "<video_id>/<10-digit frame>.jpg,<class>", e.g. "20220601_182052/0000033833.jpg,3"
_LINE_RE = re.compile(r"^(?P<video>\d{8}_\d{6})/(?P<frame>\d{10})\.jpg,(?P<label>-?\d+)$")
# "Name: id" with the shipped variants: "Metal:4", "Wood: 3 ", "Tile': 6", "Name: 3 (comment)"
_CATEGORY_RE = re.compile(r"^(?P<name>[^:]+?)\s*:\s*(?P<id>-?\d+)\s*(?:\(.*\))?\s*$")
_SPELLING = {"ruber": "rubber"}  # typos in the shipped names


@dataclass(frozen=True)
class SplitLine:
    """One line of a split file or label.txt, with where it came from (1-based line number)."""

    video_id: str
    frame: int
    label: int
    file: str
    line: int

    @property
    def frame_ref(self) -> str:
        return f"{self.video_id}/{self.frame:010d}.jpg"


@dataclass(frozen=True)
class BadLine:
    file: str
    line: int
    text: str

    def example(self) -> str:
        return f"{self.file}:{self.line}: {self.text[:80]!r}"


def clean_category_name(raw: str) -> str:
    """``"Tile'"`` → ``"tile"``, ``"Ruber"`` → ``"rubber"``, ``"Synthetic Fabric"`` →
    ``"synthetic fabric"``: lower case, stray quotes and comments removed, known typos fixed."""
    name = re.sub(r"\(.*?\)", "", raw)
    name = re.sub(r"\s+", " ", name.strip().strip("'\"` ").strip()).lower()
    return _SPELLING.get(name, name)


def parse_categories(text: str, file: str = "category_reference.txt") -> list[str]:
    """Material names indexed by class id (0..N-1); the ``-1`` (inconclusive) entry is dropped.
    Raises ``ValueError`` naming the line for anything that is not a category line, or when the
    ids are not exactly 0..N-1."""
    names: dict[int, str] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip().lstrip("\ufeff")
        if not line or line.startswith("#"):
            continue
        m = _CATEGORY_RE.match(line)
        if not m:
            raise ValueError(f"{file}:{number}: not a 'Name: id' line: {raw!r}")
        class_id = int(m["id"])
        if class_id in names:
            raise ValueError(f"{file}:{number}: class id {class_id} appears twice")
        if class_id != INCONCLUSIVE:
            names[class_id] = clean_category_name(m["name"])
    if sorted(names) != list(range(len(names))) or not names:
        raise ValueError(f"{file}: class ids are not 0..N-1: {sorted(names)}")
    return [names[i] for i in range(len(names))]


def parse_lines(text: str, file: str) -> tuple[list[SplitLine], list[BadLine]]:
    """Parse split-file (or label.txt) text. Blank lines are not data and are ignored; every other
    line is either a ``SplitLine`` or a ``BadLine``."""
    good, bad = [], []
    for number, raw in enumerate(text.split("\n"), start=1):
        line = raw.strip().lstrip("\ufeff")  # a byte-order mark (editors on Windows add one)
        if not line:
            continue
        m = _LINE_RE.match(line)
        if m:
            good.append(SplitLine(m["video"], int(m["frame"]), int(m["label"]), file, number))
        else:
            bad.append(BadLine(file, number, raw))
    return good, bad


def read_lines(path: Path) -> tuple[list[SplitLine], list[BadLine]]:
    path = Path(path)
    return parse_lines(path.read_text(encoding="utf-8", errors="replace"), path.name)


def hard_soft(material: int | None) -> int | None:
    """The authors' rule: materials {7, 8, 9, 11, 13} are soft (1), every other one hard (0)."""
    return None if material is None else int(material in TAG_SOFT_MATERIALS)


# --- the official split files --------------------------------------------------------------


@dataclass(frozen=True)
class SplitFile:
    split: str  # shard split name in the ``official`` set
    file: str  # file name in SPLIT_DIR
    task: str  # "material" or "rough"
    aliases: tuple[str, ...] = ()


OFFICIAL_FILES = (
    SplitFile("material_train", "train.txt", "material", aliases=("pretrain.txt",)),
    SplitFile("material_test", "test.txt", "material"),
    SplitFile("rough_train", "train_rough.txt", "rough"),
    SplitFile("rough_test", "test_rough.txt", "rough"),
)


def find_split_files(split_dir: Path) -> tuple[dict[str, Path], list[str]]:
    """``({split: path}, [missing file names])`` for the official files in ``split_dir``."""
    found, missing = {}, []
    for spec in OFFICIAL_FILES:
        for name in (spec.file, *spec.aliases):
            if (Path(split_dir) / name).is_file():
                found[spec.split] = Path(split_dir) / name
                break
        else:
            missing.append(spec.file)
    return found, missing


# The authors' split files, shipped verbatim in splits/tag/official/ (installed as mvitac.splits)
# with their licence and a SHA256SUMS listing; used when no --splits folder is given.
SHIPPED_SPLITS = "splits/tag/official"


def shipped_split_dir() -> Path:
    return Path(str(resources.files("mvitac.splits").joinpath("tag", "official")))


def shipped_sha256() -> dict[str, str]:
    """``{file name: sha256}`` of the shipped official files, from their SHA256SUMS."""
    text = (shipped_split_dir() / "SHA256SUMS").read_text()
    return {name.strip(): digest for digest, name in (line.split(None, 1) for line in text.splitlines())}


def split_files_record(split_dir: Path | None, sha256: dict[str, str]) -> dict:
    """Which split files a conversion reads, for its manifest's sources: the shipped copies
    (``split_dir`` None) or a given folder, and which of its files differ from the shipped ones.
    ``sha256`` is keyed by official file name (train.txt also for a pretrain.txt)."""
    shipped = shipped_sha256()
    differ = [spec.file for spec in OFFICIAL_FILES if sha256[spec.file] != shipped[spec.file]]
    return {"split_files": "shipped" if split_dir is None else "given",
            "split_dir": SHIPPED_SPLITS if split_dir is None else str(Path(split_dir).resolve()),
            "differs_from_shipped": differ}


def valid_label(task: str, label: int, num_materials: int) -> bool:
    return 0 <= label < num_materials if task == "material" else label in (0, 1)
