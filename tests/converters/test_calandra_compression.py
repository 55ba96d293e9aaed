"""Calandra files compressed the ways deepdish (through PyTables) and h5py can write them convert
pixel-exact: the shards equal those of the zlib-compressed file with the same pixels."""

from __future__ import annotations

import h5py
import pytest

import mvitac.converters.calandra.h5read as h5read
from calandra_helpers import shard_hashes
from mvitac.converters.calandra.convert import convert_calandra
from mvitac.converters.options import ConvertOptions
from mvitac.errors import ConversionError
from mvitac.synthetic.calandra import COMPRESSIONS, generate_calandra

PHASES = ("before", "during", "after")
OBJECTS = ["lime", "metal_can"]  # one train and one test object of the 40-object split


def convert(raw, out):
    return convert_calandra(raw, out, split="mvitac-40", phases=PHASES, opts=ConvertOptions())


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    raw = tmp_path_factory.mktemp("zlib")
    generate_calandra(raw, files=1, grasps_per_file=4, seed=7, objects=OBJECTS)
    out = tmp_path_factory.mktemp("zlib_out")
    manifest = convert(raw, out)
    assert manifest.skipped == {}
    return raw, shard_hashes(out / "calandra")


@pytest.mark.parametrize("compression", [c for c in COMPRESSIONS if c != "zlib"])
def test_pytables_compressions_convert_pixel_exact(reference, tmp_path, compression):
    raw = tmp_path / "raw"
    generate_calandra(raw, files=1, grasps_per_file=4, seed=7, objects=OBJECTS,
                      compression=compression)
    with h5py.File(raw / "calandra_corl2017_000.h5", "r") as f:  # really written that way
        plist = f["data/i0/gelsightA_during"].id.get_create_plist()
        names = {plist.get_filter(i)[3].decode() for i in range(plist.get_nfilters())}
    assert compression.split(":")[0] in names or (compression == "bzip2" and "bzip2" in names)
    manifest = convert(raw, tmp_path / "out")
    assert manifest.skipped == {}
    assert shard_hashes(tmp_path / "out" / "calandra") == reference[1]


def rewrite_with_h5py(src, dst, **compression):
    """The same file re-written by h5py with another filter (lzf, szip: not PyTables')."""
    with h5py.File(src, "r") as a, h5py.File(dst, "w") as b:
        def copy(name, node):
            if isinstance(node, h5py.Group):
                group = b.require_group(name)
            else:
                group = b.create_dataset(name, data=node[()], chunks=True, **compression)
            for key, value in node.attrs.items():
                group.attrs[key] = value
        a.visititems(copy)


@pytest.mark.parametrize("filter_name", ["lzf", "szip", "gzip"])
def test_h5py_filters_convert_pixel_exact(reference, tmp_path, filter_name):
    if filter_name == "szip" and not h5py.h5z.filter_avail(h5py.h5z.FILTER_SZIP):
        pytest.skip("this h5py build has no szip")
    raw = tmp_path / "raw"
    raw.mkdir()
    rewrite_with_h5py(reference[0] / "calandra_corl2017_000.h5", raw / "calandra_corl2017_000.h5",
                      compression=filter_name)
    manifest = convert(raw, tmp_path / "out")
    assert manifest.skipped == {}
    assert shard_hashes(tmp_path / "out" / "calandra") == reference[1]


def test_a_filter_that_cannot_be_decoded_stops_the_run_naming_it(tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    generate_calandra(raw, files=1, grasps_per_file=2, seed=7, objects=OBJECTS,
                      compression="blosc:lz4")
    real = h5py.h5z.filter_avail
    monkeypatch.setattr(h5read.h5py.h5z, "filter_avail", lambda i: i != 32001 and real(i))
    with pytest.raises(ConversionError, match=r"calandra_corl2017_000.h5:/data/i0/\S+: compressed "
                                              r"with HDF5 filter 32001 \(blosc\), which this "
                                              r"installation cannot decode"):
        convert(raw, tmp_path / "out")
    assert not (tmp_path / "out" / "calandra" / "manifest.json").exists()
