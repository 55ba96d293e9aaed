"""The four downstream tasks of the paper: which label, how many classes, which images.

A task names the json label it predicts and the tactile fields it feeds the tactile encoder. Grasp
success uses only the ``during`` phase (``after`` shows the outcome, ``before`` shows nothing yet)
and the two GelSight images stacked to 6 channels.
"""

from __future__ import annotations

from dataclasses import dataclass

from . import schema

MATERIAL_NAMES = ("concrete", "plastic", "glass", "wood", "metal", "brick", "tile", "leather",
                  "synthetic fabric", "natural fabric", "rubber", "paper", "tree", "grass", "soil",
                  "rock", "gravel", "sand", "plants", "others")  # docs/shards.md, label encodings
MODALITIES = ("tactile", "tactile+vision")


@dataclass(frozen=True)
class Task:
    name: str
    label: str  # the json key holding the class index (or null when unknown)
    class_names: tuple[str, ...]
    dataset: str  # "tag" or "calandra": what the shards must be
    tactile_fields: tuple[str, ...]  # one GelSight (3 channels) or left + right (6)
    phase: str | None = None  # keep only samples of this Calandra phase

    @property
    def num_classes(self) -> int:
        return len(self.class_names)

    @property
    def tactile_channels(self) -> int:
        return 3 * len(self.tactile_fields)

    def fields(self, modality: str) -> tuple[str, ...]:
        """Image fields the encoders read for ``modality``."""
        return self.tactile_fields + ((schema.VISION,) if "vision" in modality else ())


TASKS = {
    "material": Task("material", "material", MATERIAL_NAMES, "tag", (schema.TACTILE,)),
    "hard_soft": Task("hard_soft", "hard_soft", schema.HARD_SOFT_NAMES, "tag", (schema.TACTILE,)),
    "rough_smooth": Task("rough_smooth", "rough_smooth", schema.ROUGH_SMOOTH_NAMES, "tag",
                         (schema.TACTILE,)),
    "grasp": Task("grasp", "success", schema.GRASP_NAMES, "calandra",
                  (schema.TACTILE_LEFT, schema.TACTILE_RIGHT), phase="during"),
}


DATASET_NAMES = {"tag": "Touch-and-Go", "calandra": "Calandra et al., 'The Feeling of Success'"}


def check_dataset(task: Task, dataset: str, where: object) -> None:
    """A one-line error when ``task`` is asked of shards of another dataset (e.g. grasp of TAG)."""
    if dataset != task.dataset:
        others = ", ".join(t.name for t in TASKS.values() if t.dataset == dataset) or "none"
        raise ValueError(f"task {task.name} needs {task.dataset} shards "
                         f"({DATASET_NAMES.get(task.dataset, task.dataset)}: "
                         f"{', '.join(task.tactile_fields)}); {where} holds "
                         f"{dataset} shards ({DATASET_NAMES.get(dataset, dataset)}), whose tasks "
                         f"are: {others}")


def get_task(name: str) -> Task:
    if name not in TASKS:
        raise ValueError(f"unknown task {name!r} (choose from {', '.join(TASKS)})")
    return TASKS[name]


def check_modality(modality: str) -> str:
    if modality not in MODALITIES:
        raise ValueError(f"unknown modality {modality!r} (choose from {', '.join(MODALITIES)})")
    return modality


def task_labels(metas: list[dict], task: Task, where: str = "") -> tuple[list[int], list[int], dict]:
    """(indices of the samples with a label, their labels, {reason: count} of the excluded).

    A null label (unknown for that sample, e.g. a frame outside the rough/smooth split) excludes
    the sample and is counted; a missing label key or a value outside the classes is an error."""
    indices, labels, null = [], [], 0
    for i, meta in enumerate(metas):
        if task.label not in meta:
            raise ValueError(f"sample {meta.get('key')!r}{where} has no {task.label!r} label: task "
                             f"{task.name} needs {task.dataset} shards")
        value = meta[task.label]
        if value is None:
            null += 1
            continue
        if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value < task.num_classes:
            raise ValueError(f"sample {meta.get('key')!r}{where}: {task.label} = {value!r} is not a "
                             f"class of task {task.name} (0..{task.num_classes - 1})")
        indices.append(i)
        labels.append(value)
    return indices, labels, ({f"{task.label} is null": null} if null else {})
