"""Lazy reading of Calandra grasp files with plain h5py: one grasp group, one phase at a time.

The published loaders ``deepdish.io.load`` the whole file (~6 GB decoded); here only the three
arrays of one (grasp, phase) are in memory at once. Shapes and dtypes are checked from the HDF5
metadata before any pixel is decompressed.
"""

from __future__ import annotations

import re
from typing import Iterator

import h5py
import hdf5plugin  # noqa: F401  registers blosc, blosc2, bzip2, lz4, zstd, ... with HDF5
import numpy as np

from mvitac.errors import UnsupportedCompression
from mvitac.shards import schema

DATA_GROUP = "data"
GRASP_RE = re.compile(r"^i(\d+)$")
# shard field -> dataset name prefix in a grasp group (suffix: _before / _during / _after)
CAMERAS = {schema.VISION: "kinectA_rgb", schema.TACTILE_LEFT: "gelsightA",
           schema.TACTILE_RIGHT: "gelsightB"}


class BadGrasp(Exception):
    """A grasp (or one phase of it) that cannot become a sample; ``reason`` is the skip reason."""

    def __init__(self, reason: str, detail: str = ""):
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason, self.detail = reason, detail


NOT_A_GRASP = "not a grasp group (want /data/i<N>)"
MAX_NAME_BYTES = 255  # the longest of the 105 published object names has 48
BROKEN_NODE = "unreadable /data node (a broken link?)"
SAME_INDEX = "two grasp groups with one index (e.g. i3 and i03)"


def _node_class(group: h5py.Group, name: str):
    try:
        return group.get(name, getclass=True)
    except (KeyError, OSError, RuntimeError, ValueError):  # a dangling soft or external link
        return None


def grasp_groups(h5: h5py.File) -> tuple[list[tuple[int, str]], list[tuple[str, str]]]:
    """``([(index, name), ...] in numeric order, [(skip reason, name), ...])`` of ``/data``.

    The index is the integer in the name (``i17`` → 17): h5py lists ``i0, i1, i10, …``. Groups
    that share an index are all skipped: which of them is the grasp cannot be told."""
    if DATA_GROUP not in h5 or not isinstance(h5[DATA_GROUP], h5py.Group):
        raise BadGrasp("no /data group in file")
    data, by_index, others = h5[DATA_GROUP], {}, []
    for name in data:
        if not isinstance(name, str):  # h5py gives a name that is not UTF-8 as bytes
            others.append((NOT_A_GRASP, ascii(name)))
            continue
        m, kind = GRASP_RE.match(name), _node_class(data, name)
        if kind is None:
            others.append((BROKEN_NODE, str(name)))
        elif m and kind is h5py.Group:
            by_index.setdefault(int(m[1]), []).append(name)
        else:
            others.append((NOT_A_GRASP, str(name)))
    grasps = []
    for index, names in sorted(by_index.items()):
        if len(names) == 1:
            grasps.append((index, names[0]))
        else:
            others += [(SAME_INDEX, name) for name in names]
    return grasps, others


def as_text(value) -> str:
    """``object_name`` as PyTables/deepdish stores it (bytes, numpy bytes, str, 1-element array)."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bytes, np.bytes_)):
        try:
            return bytes(value).decode("utf-8").strip()
        except UnicodeDecodeError:
            raise BadGrasp("object_name is not text", repr(value)) from None
    if isinstance(value, (str, np.str_)):
        try:  # h5py decodes non-UTF-8 bytes of a str attribute to lone surrogates
            return str(value).encode("utf-8").decode("utf-8").strip()
        except UnicodeEncodeError:
            raise BadGrasp("object_name is not text", ascii(str(value))) from None
    raise BadGrasp("object_name is not text", f"{type(value).__name__} {value!r}")


def as_success(value) -> int:
    """``is_gripping``: a PyTables bool that h5py returns as uint8 (or bool) → 0 or 1."""
    if isinstance(value, np.ndarray) and value.size == 1:
        value = value.reshape(()).item()
    if isinstance(value, (bool, np.bool_)):
        return int(value)
    if isinstance(value, (int, np.integer)) and int(value) in (0, 1):
        return int(value)
    raise BadGrasp("is_gripping is not a bool", repr(value))


def grasp_labels(group: h5py.Group) -> tuple[str, int]:
    """``(object name, success)`` from the group's attributes; PyTables' own attributes
    (CLASS, TITLE, VERSION, ...) are ignored."""
    for attr in ("object_name", "is_gripping"):
        if attr not in group.attrs:
            raise BadGrasp(f"missing attribute {attr}")
    name = as_text(group.attrs["object_name"])
    if not name:
        raise BadGrasp("object_name is empty")
    if len(name.encode()) > MAX_NAME_BYTES:  # no object is; it would flood manifest and report
        raise BadGrasp(f"object_name longer than {MAX_NAME_BYTES} bytes",
                       f"{name[:60]}... ({len(name.encode()):,} bytes)")
    return name, as_success(group.attrs["is_gripping"])


def check_image(group: h5py.Group, dataset: str) -> h5py.Dataset:
    """The dataset if it is an H×W×3 uint8 image, from metadata only."""
    node = group.get(dataset)
    if node is None:
        raise BadGrasp(f"missing dataset {dataset.rsplit('_', 1)[0]}_<phase>", dataset)
    if not isinstance(node, h5py.Dataset):
        raise BadGrasp("not an image dataset", dataset)
    if node.dtype != np.uint8:
        raise BadGrasp("wrong dtype (want uint8)", f"{dataset} {node.dtype}")
    if node.ndim != 3 or node.shape[2] != 3 or min(node.shape) == 0:
        raise BadGrasp("wrong shape (want H x W x 3)", f"{dataset} {node.shape}")
    check_filters(node)
    check_written(node)
    return node


def check_written(node: h5py.Dataset) -> None:
    """A dataset created but never (or only partly) written reads as its fill value, a black
    image, without any error: refuse it from the storage HDF5 allocated (in the file: virtual
    datasets and external storage keep their data elsewhere)."""
    plist = node.id.get_create_plist()
    if plist.get_layout() == h5py.h5d.VIRTUAL or plist.get_external_count():
        return
    if node.id.get_storage_size() == 0:
        raise BadGrasp("image data never written", node.name)
    if node.chunks is not None:
        expected = int(np.prod([-(-n // c) for n, c in zip(node.shape, node.chunks)]))
        if node.id.get_num_chunks() < expected:
            raise BadGrasp("image data partly never written (chunks missing)", node.name)


def check_filters(node: h5py.Dataset) -> None:
    """Raise ``UnsupportedCompression`` naming the filter when HDF5 cannot decode the dataset
    (deepdish offers blosc, bzip2, lzo and others through PyTables; h5py alone reads only gzip,
    lzf and szip, hdf5plugin adds blosc, blosc2, bzip2, lz4, zstd and more)."""
    plist = node.id.get_create_plist()
    for i in range(plist.get_nfilters()):
        filter_id, _, _, name = plist.get_filter(i)
        if not h5py.h5z.filter_avail(filter_id):
            label = name.decode(errors="replace") or "unnamed"
            raise UnsupportedCompression(
                f"{node.file.filename}:{node.name}: compressed with HDF5 filter {filter_id} "
                f"({label}), which this installation cannot decode; install its HDF5 plugin "
                "(HDF5_PLUGIN_PATH) and rerun")


def phase_images(group: h5py.Group, phase: str) -> dict[str, np.ndarray]:
    """``{field: H×W×3 uint8 RGB}`` of one phase. Raises BadGrasp before reading pixels when a
    dataset is missing or malformed, or when the two GelSights differ in shape."""
    nodes = {field: check_image(group, f"{prefix}_{phase}") for field, prefix in CAMERAS.items()}
    left, right = nodes[schema.TACTILE_LEFT], nodes[schema.TACTILE_RIGHT]
    if left.shape != right.shape:
        raise BadGrasp("GelSight A and B differ in shape", f"{phase}: {left.shape} vs {right.shape}")
    try:
        return {field: node[()] for field, node in nodes.items()}
    except (OSError, ValueError, RuntimeError) as e:  # corrupt chunk, failed decompression
        raise BadGrasp("unreadable grasp data", f"{phase}: {e}") from None


def iter_phases(group: h5py.Group, phases) -> Iterator[tuple[str, dict | BadGrasp]]:
    """``(phase, images)`` per phase, or ``(phase, BadGrasp)`` for a phase that cannot be read,
    so that one bad phase does not cost the others."""
    for phase in phases:
        try:
            yield phase, phase_images(group, phase)
        except BadGrasp as e:
            yield phase, e
