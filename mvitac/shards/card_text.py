"""The prose of a dataset card: licence terms, citations and how to load, per source dataset."""

from __future__ import annotations

from . import schema
from .model import Manifest

MVITAC_BIBTEX = """@inproceedings{dave2024mvitac,
  title     = {Multimodal Visual-Tactile Representation Learning through Self-Supervised Contrastive Pre-Training},
  author    = {Dave, Vedant and Lygerakis, Fotios and Rueckert, Elmar},
  booktitle = {IEEE International Conference on Robotics and Automation (ICRA)},
  year      = {2024},
  eprint    = {2401.12024},
  archivePrefix = {arXiv}
}"""

TAG_BIBTEX = """@inproceedings{yang2022touch,
  title     = {Touch and Go: Learning from Human-Collected Vision and Touch},
  author    = {Yang, Fengyu and Ma, Chenyang and Zhang, Jiacheng and Zhu, Jing and Yuan, Wenzhen and Owens, Andrew},
  booktitle = {Advances in Neural Information Processing Systems (NeurIPS), Datasets and Benchmarks Track},
  year      = {2022}
}"""

CALANDRA_BIBTEX = """@inproceedings{calandra2017feeling,
  title     = {The Feeling of Success: Does Touch Sensing Help Predict Grasp Outcomes?},
  author    = {Calandra, Roberto and Owens, Andrew and Upadhyaya, Manu and Yuan, Wenzhen and Lin, Justin and Adelson, Edward H. and Levine, Sergey},
  booktitle = {Conference on Robot Learning (CoRL)},
  year      = {2017}
}"""

SOURCES = {
    "tag": {
        "pretty_name": "Touch and Go (mvitac shards)",
        "license": "cc-by-4.0",
        "task_categories": ["image-classification", "robotics"],
        "tags": ["visuo-tactile", "tactile", "gelsight", "material-classification", "webdataset",
                 "mvitac"],
        "terms": [
            "The Touch and Go dataset (Yang et al., NeurIPS 2022) is released under the Creative "
            "Commons Attribution 4.0 International licence (CC BY 4.0). These shards are a "
            "format conversion of it (frames paired and re-packed; JPEG bytes passed through "
            "where the source was JPEG) and stay under CC BY 4.0: you may share and adapt them, "
            "also commercially, provided you credit the original authors (cite the paper below), "
            "link the licence and say that the data was converted.",
        ],
        "bibtex": TAG_BIBTEX,
    },
    "calandra": {
        "pretty_name": "The Feeling of Success grasping data (mvitac shards)",
        "license": "cc-by-nc-nd-4.0",
        "task_categories": ["image-classification", "robotics"],
        "tags": ["visuo-tactile", "tactile", "gelsight", "grasping", "webdataset", "mvitac"],
        "terms": [
            "The grasping dataset of Calandra et al., \"The Feeling of Success\" (CoRL 2017), is "
            "released under the Creative Commons Attribution-NonCommercial-NoDerivatives 4.0 "
            "International licence (CC BY-NC-ND 4.0): non-commercial use only, with credit to "
            "the authors (cite the paper below).",
            "**Redistribution is limited.** NoDerivatives allows sharing only the material as "
            "released; these shards are re-encoded (JPEG) and re-packed, i.e. adapted material. "
            "Do not publish or share these converted shards (for example on the Hugging Face "
            "Hub) unless the licensors allow it: share the conversion command instead "
            "(`mvitac-convert calandra`), so that each user converts the original release.",
        ],
        "bibtex": CALANDRA_BIBTEX,
    },
    "unknown": {
        "pretty_name": "mvitac shards", "license": "other",
        "task_categories": ["image-classification"], "tags": ["webdataset", "mvitac"],
        "terms": ["The licence of the source data applies."], "bibtex": "",
    },
}


def _split_table(manifest: Manifest, configs) -> list[str]:
    lines = ["| config | split | shards on disk | samples | episodes | shards |",
             "|---|---|---|---:|---:|---:|"]
    for c in configs:
        for hf_split, split in c.splits.items():
            info = manifest.split_sets[c.split_set].splits[split]
            lines.append(f"| `{c.name}`{' (default)' if c.default else ''} | {hf_split} | "
                         f"`{c.split_set}/{split}-*.tar` | {info.count:,} | "
                         f"{info.episodes:,} | {len(info.shards)} |")
    lines.append("")
    for c in configs:
        disjoint = manifest.split_sets[c.split_set].disjoint
        pair = sorted(c.splits.values())
        if len(pair) == 2:
            leak_free = any(sorted(p) == pair for p in disjoint)
            lines.append(f"- `{c.name}`: " + (
                "train and test share no episode (video or object)." if leak_free else
                "train and test are the source's own lists and may share episodes (see the "
                "manifest's notes)."))
    return lines


def _load_lines(manifest: Manifest, configs) -> list[str]:
    first = next((c for c in configs if c.default), configs[0] if configs else None)
    if first is None:
        return []
    train = first.splits.get("train", next(iter(first.splits.values())))
    index = f"{first.split_set}/{train}.wids.json"
    return [
        "## Load", "",
        "The shards are WebDataset tars; the format is documented in mvitac's `docs/shards.md` "
        "and `docs/use-the-shards.md`.", "",
        "```python",
        "from datasets import load_dataset  # Hugging Face datasets, one config at a time",
        f"ds = load_dataset(\"path/to/this/folder\", \"{first.name}\")",
        "",
        "from mvitac.data import load_split  # a torch dataset: tensors, integer labels, len()",
        f"train = load_split(\"path/to/this/folder\", \"{first.split_set}\", \"{train}\")",
        "",
        "import wids  # map-style random access through the split's shard index",
        f"ds = wids.ShardListDataset(\"path/to/this/folder/{index}\", transformations=[])",
        "```", "",
        "Never enable pickle decoding on these (or any downloaded) shards: no member is a pickle.",
    ]


def body_lines(manifest: Manifest, configs) -> list[str]:
    source = SOURCES.get(manifest.dataset, SOURCES["unknown"])
    lines = ["", f"# {source['pretty_name']}", "",
             f"Written by `mvitac-convert {manifest.dataset}` (mvitac {manifest.tool_version}, "
             f"shard format {manifest.format_version}). `manifest.json` beside this card lists "
             "every shard with its sample count and sha256, the options, the sources read and "
             "every input skipped; each split has a wids index `<split-set>/<split>.wids.json`.",
             "", "## Licence", ""]
    for paragraph in source["terms"]:
        lines += [paragraph, ""]
    lines += ["The mvitac code that wrote these shards is MIT-licensed; that licence does not "
              "cover the data.", "", "## Configs and splits", ""]
    lines += _split_table(manifest, configs) + [""] + _load_lines(manifest, configs)
    lines += ["", "## Fields", "", "Per sample: " + ", ".join(f"`{f}`" for f in manifest.fields), ""]
    types = schema.JSON_TYPES.get(manifest.dataset, {})
    for name, vocab in sorted(manifest.labels.items()):
        if types.get(name) == "string":  # stored as its name, e.g. "during"
            lines.append(f"- `{name}` (text): " + ", ".join(vocab))
        else:
            lines.append(f"- `{name}`: " + ", ".join(f"{i} = {v}" for i, v in enumerate(vocab)))
    lines += ["", "A label unknown for a sample is `null`.", ""]
    skipped = manifest.skipped
    lines += [f"Skipped inputs: {sum(skipped.values()):,}"]
    lines += [f"- {reason}: {n:,}" for reason, n in sorted(skipped.items())]
    lines += ["", "## Citation", "",
              "Cite the source dataset and, if you use the MViTac method, its paper:", "",
              "```bibtex", *([source["bibtex"], ""] if source["bibtex"] else []), MVITAC_BIBTEX,
              "```"]
    return lines
