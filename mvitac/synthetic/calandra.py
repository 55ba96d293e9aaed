"""Synthetic raw Calandra "Feeling of Success" files (``mvitac synth calandra OUT``).

Files ``calandra_corl2017_NNN.h5`` are written with PyTables exactly the way deepdish stores a list of
dicts (the layout of the real download): a group ``/data`` titled ``list:N`` whose children
``i0 … i<N-1>`` are groups titled ``dict:11``; each holds nine uint8 arrays
``{kinectA_rgb,gelsightA,gelsightB}_{before,during,after}`` (zlib + shuffle, PyTables' automatic
chunks) and two attributes: ``is_gripping`` (a bool, read back by h5py as uint8) and ``object_name``
(bytes). PyTables adds its own CLASS/TITLE/VERSION attributes, deepdish its
``DEEPDISH_IO_VERSION`` on the root. The pictures follow the rule in ``calandra_scene``.
"""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Sequence

import numpy as np
import tables
from tqdm import tqdm

from ..shards.schema import CALANDRA_PHASES
from . import calandra_scene as scene

DEEPDISH_IO_VERSION = 12
# zlib as in the real files (deepdish's default); level 1 keeps generation fast, the reader does
# not care about the level.
FILTERS = tables.Filters(complevel=1, complib="zlib", shuffle=True)
# What deepdish's ``dd.io.save(..., compression=...)`` wrote through PyTables in its time (blosc
# was its default before 2016); lzo only where PyTables was built with it. Blosc2 postdates
# deepdish (and is very slow to write at these chunk sizes), so it is left out.
COMPRESSIONS = tuple(c for c in tables.filters.all_complibs if not c.startswith("blosc2")
                     and (c != "lzo" or tables.which_lib_version("lzo")))

# Real object names, chosen so that both published splits select data from the default set:
# (mvitac-40 split, objects split) = (train, train), (train, test), (test, train), (test, test),
# and objects outside the 40 in either objects split.
DEFAULT_OBJECTS = (
    "red_apple", "aspirin", "plastic_duck", "fox_head",  # 40: train, objects: train
    "lime", "plastic_cow",  # 40: train, objects: test
    "metal_can", "soft_zebra",  # 40: test, objects: train
    "fake_flower_in_pot",  # 40: test, objects: test
    "pig", "soda_can", "blue_painted_glass",  # not in the 40, objects: train
    "bag_pack",  # not in the 40, objects: test
)
RUN_LENGTH = 2  # consecutive grasps of the same object, as in the real sessions


def file_name(index: int) -> str:
    return f"calandra_corl2017_{index:03d}.h5"


def hashed_rng(*parts) -> np.random.Generator:
    """A generator seeded by the sha256 of ``parts`` joined by ":": one per grasp (so a grasp does
    not depend on how many came before it) and one per file's session."""
    digest = hashlib.sha256(":".join(map(str, parts)).encode()).digest()
    return np.random.default_rng(int.from_bytes(digest[:8], "little"))


def object_schedule(objects: Sequence[str], total: int, seed: int) -> list[str]:
    """The object of every grasp across all files: runs of RUN_LENGTH grasps cycling through a
    seeded order of the objects, so each object recurs in several files."""
    order = list(objects)
    np.random.default_rng(seed).shuffle(order)
    return [order[(g // RUN_LENGTH) % len(order)] for g in range(total)]


def grasp_arrays(look: scene.ObjectLook, draw: scene.GraspDraw, real_size: bool) -> dict[str, np.ndarray]:
    kinect = scene.REAL_KINECT if real_size else scene.SMALL_KINECT
    gel = scene.REAL_GELSIGHT if real_size else scene.SMALL_GELSIGHT
    arrays = {}
    for phase in CALANDRA_PHASES:
        arrays[f"kinectA_rgb_{phase}"] = scene.kinect_image(look, draw, phase, kinect)
        arrays[f"gelsightA_{phase}"] = scene.gelsight_image(look, draw, phase, "A", gel)
        arrays[f"gelsightB_{phase}"] = scene.gelsight_image(look, draw, phase, "B", gel)
    return arrays


def write_grasp(h5: tables.File, parent, name: str, arrays: dict[str, np.ndarray],
                success: bool, object_name: str, filters: tables.Filters = FILTERS) -> None:
    group = h5.create_group(parent, name, f"dict:{len(arrays) + 2}")
    for key, array in arrays.items():
        node = h5.create_carray(group, key, atom=tables.Atom.from_dtype(array.dtype),
                                shape=array.shape, filters=filters)
        node[:] = array
    group._v_attrs.is_gripping = bool(success)
    group._v_attrs.object_name = object_name.encode()


def generate_calandra(out: Path, *, files: int = 3, grasps_per_file: int = 14, real_size: bool = False,
                      seed: int = 0, objects: Sequence[str] | None = None,
                      last_file_grasps: int | None = None, compression: str = "zlib",
                      nuisance: bool = True) -> list[Path]:
    """Write ``files`` synthetic raw files into ``out`` and return their paths.

    ``last_file_grasps`` gives the last file a different length (the real last file has 46);
    ``compression`` is a PyTables complib (``COMPRESSIONS``), as deepdish passes it through.
    ``nuisance=False``: ideal captures (no lighting, wear, pose or depth variation) whose contact
    shows the outcome without ambiguity."""
    if compression not in COMPRESSIONS:
        raise ValueError(f"compression must be one of {', '.join(COMPRESSIONS)}")
    filters = tables.Filters(complevel=FILTERS.complevel, complib=compression, shuffle=True)
    objects = tuple(objects or DEFAULT_OBJECTS)
    if files < 1 or grasps_per_file < 1 or not objects:
        raise ValueError("need at least one file, one grasp per file and one object")
    counts = [grasps_per_file] * files
    if last_file_grasps is not None:
        counts[-1] = last_file_grasps
    schedule = object_schedule(objects, sum(counts), seed)
    looks = {name: scene.object_look(name) for name in objects}
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths, g = [], 0
    bar = tqdm(total=sum(counts), desc="synthetic calandra", unit="grasp", disable=None)
    for f, n in enumerate(counts):
        path = out / file_name(f)
        tmp = path.with_name(f".tmp-{path.name}")
        session = scene.draw_session(hashed_rng("calandra-session", seed, f)) if nuisance else None
        with tables.open_file(tmp, mode="w") as h5:
            h5.root._v_attrs["DEEPDISH_IO_VERSION"] = DEEPDISH_IO_VERSION
            data = h5.create_group(h5.root, "data", f"list:{n}")
            for i in range(n):
                name = schedule[g]
                draw = scene.draw_grasp(looks[name], hashed_rng("calandra", seed, f, i), session,
                                        (scene.REAL_KINECT if real_size else scene.SMALL_KINECT)[1])
                write_grasp(h5, data, f"i{i}", grasp_arrays(looks[name], draw, real_size),
                            draw.success, name, filters)
                g += 1
                bar.update()
        tmp.replace(path)
        paths.append(path)
    bar.close()
    return paths
