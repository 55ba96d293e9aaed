"""``croissant.json``: the dataset folder described in Croissant 1.1 (MLCommons' JSON-LD for ML
datasets, https://mlcommons.org/croissant/), generated from the manifest beside the card.

- ``distribution``: every shard as a ``cr:FileObject`` (its path relative to the folder as
  ``contentUrl``, ``sha256``, ``contentSize``), and per split one ``cr:FileSet`` per member kind
  (``*.json``, ``*.vision.jpg``, ...) contained in that split's shards.
- ``recordSet``, per split ``<split-set>/<split>``: one record per sample, with its ``key``, its
  ``json`` (every label and the provenance, as text) and one image per image field, joined on the
  key; and ``<split-set>/<split>/labels``: the key, the episode and every label as a column of
  its own (``jsonPath`` into the sample's json; the vocabulary in its description).
- licence, citation (the source dataset's BibTeX), homepage, keywords.

mlcroissant (1.1.1) reads the records of ``<split-set>/<split>`` straight from the tars; it does
not apply ``jsonPath`` to json files inside an archive, so it validates the ``labels`` record
sets but cannot generate their records (read the labels from the ``json`` field there).
"""

from __future__ import annotations

import json
from pathlib import Path

from . import schema
from .card_text import MVITAC_BIBTEX, SOURCES
from .model import Manifest, SplitInfo
from .tario import write_bytes_atomic

CROISSANT = "croissant.json"
CONFORMS_TO = "http://mlcommons.org/croissant/1.1"
TAR = "application/x-tar"
FORMATS = {"jpg": "image/jpeg", "jpeg": "image/jpeg", "png": "image/png",
           "json": "application/json"}
LICENCE_URLS = {"cc-by-4.0": "https://creativecommons.org/licenses/by/4.0/",
                "cc-by-nc-nd-4.0": "https://creativecommons.org/licenses/by-nc-nd/4.0/"}
HOMEPAGES = {"tag": "https://touch-and-go.github.io/",
             "calandra": "https://sites.google.com/view/the-feeling-of-success/"}
CROISSANT_TYPES = {"string": "sc:Text", "int64": "sc:Integer"}

# The Croissant 1.1 @context as mlcroissant writes it (its make_context for 1.1)
CONTEXT = {
    "@language": "en", "@vocab": "https://schema.org/", "arrayShape": "cr:arrayShape",
    "citeAs": "cr:citeAs", "column": "cr:column", "conformsTo": "dct:conformsTo",
    "containedIn": "cr:containedIn", "cr": "http://mlcommons.org/croissant/",
    "rai": "http://mlcommons.org/croissant/RAI/", "data": {"@id": "cr:data", "@type": "@json"},
    "dataType": {"@id": "cr:dataType", "@type": "@vocab"}, "dct": "http://purl.org/dc/terms/",
    "description": {"@container": "@language"}, "equivalentProperty": "cr:equivalentProperty",
    "examples": {"@id": "cr:examples", "@type": "@json"}, "extract": "cr:extract",
    "field": "cr:field", "fileProperty": "cr:fileProperty", "fileObject": "cr:fileObject",
    "fileSet": "cr:fileSet", "format": "cr:format", "includes": "cr:includes",
    "isArray": "cr:isArray", "isLiveDataset": "cr:isLiveDataset", "jsonPath": "cr:jsonPath",
    "key": "cr:key", "md5": "cr:md5", "name": {"@container": "@language"},
    "parentField": "cr:parentField", "path": "cr:path", "recordSet": "cr:recordSet",
    "references": "cr:references", "regex": "cr:regex", "repeated": "cr:repeated",
    "replace": "cr:replace", "samplingRate": "cr:samplingRate", "sc": "https://schema.org/",
    "separator": "cr:separator", "source": "cr:source", "subField": "cr:subField",
    "transform": "cr:transform",
}
KEY_OF_MEMBER = r"^([^.]+)\..*$"  # a member "<key>.<field>": WebDataset's key is up to the first dot


def _ref(node_id: str) -> dict:
    return {"@id": node_id}


def _node(kind: str, node_id: str, **rest) -> dict:
    """A ``cr:<kind>`` node, named by its id."""
    return {"@type": f"cr:{kind}", "@id": node_id, "name": node_id, **rest}


def _field(node_id: str, data_type: str, source: dict, description: str = "", **extra) -> dict:
    described = {"description": description} if description else {}
    return _node("Field", node_id, dataType=data_type, **described, source=source, **extra)


def _from_member(file_set: str, prop: str) -> dict:
    source = {"fileSet": _ref(file_set), "extract": {"fileProperty": prop}}
    if prop == "filename":
        source["transform"] = {"regex": KEY_OF_MEMBER}
    return source


def _file_objects(split_set: str, info: SplitInfo) -> list[dict]:
    return [_node("FileObject", f"{split_set}/{s.name}", contentUrl=f"{split_set}/{s.name}",
                  encodingFormat=TAR, sha256=s.sha256, contentSize=f"{s.bytes} B",
                  description=f"{s.count} samples") for s in info.shards]


def _file_sets(base: str, fields: list[str], shard_ids: list[str]) -> list[dict]:
    return [_node("FileSet", f"{base}/files/{field}",
                  description=f"the {field} member of every sample of {base}",
                  containedIn=[_ref(i) for i in shard_ids],
                  encodingFormat=FORMATS[field.rsplit(".", 1)[-1]], includes=f"*.{field}")
            for field in fields]


def _joined(node: str, left: dict, right: dict, description: str) -> dict:
    """A record set of ``left``'s fields and ``right``'s, joined on their keys: mlcroissant joins
    two sources per record set, so several members are joined one at a time."""
    left_key, right_key = left["key"]["@id"], right["key"]["@id"]
    fields = [_field(f"{node}/key", "sc:Text", {"field": _ref(left_key)}, "the sample key",
                     references={"field": _ref(right_key)})]
    for side in (left, right):
        fields += [_field(f"{node}/{f['@id'].rsplit('/', 1)[-1]}", f["dataType"],
                          {"field": _ref(f["@id"])}, f.get("description", ""))
                   for f in side["field"] if f["@id"] not in (left_key, right_key)]
    return _node("RecordSet", node, key=_ref(f"{node}/key"), description=description, field=fields)


def _member_record_set(base: str, field: str) -> dict:
    """``<base>/members/<field>``: each sample's key and its ``field`` member."""
    file_set, node = f"{base}/files/{field}", f"{base}/members/{field}"
    name = field.split(".")[0]
    data_type = "sc:Text" if field == schema.META else "sc:ImageObject"
    what = ("its json: every label and the provenance (the labels as columns: "
            f"{base}/labels)") if field == schema.META else f"its {field} member"
    return _node("RecordSet", node, key=_ref(f"{node}/key"),
                 description=f"the {field} member of every sample of {base}, by key",
                 field=[_field(f"{node}/key", "sc:Text", _from_member(file_set, "filename"),
                               "the sample key (the member's name up to its first dot)"),
                        _field(f"{node}/{name}", data_type, _from_member(file_set, "content"),
                               f"the sample's {what}")])


def _samples_record_sets(base: str, members: list[str], count: int) -> list[dict]:
    """Per member a record set, then joined one member at a time; the last join is ``base``:
    one record per sample with its key, json and images."""
    parts = [_member_record_set(base, f) for f in members]
    out, joined = list(parts), parts[0]
    for i, part in enumerate(parts[1:], start=1):
        last = i == len(parts) - 1
        node = base if last else f"{base}/joined/{i}"
        joined = _joined(node, joined, part, f"the {count} samples of split {base}" if last else
                         f"{', '.join(members[:i + 1])} of the samples of {base}, joined")
        out.append(joined)
    return out


def _label_description(name: str, vocab: tuple[str, ...], kind: str) -> str:
    if kind == "string":
        return f"{name}: one of {', '.join(vocab)}; null where unknown"
    return f"{name}: " + ", ".join(f"{i} = {v}" for i, v in enumerate(vocab)) + "; null where unknown"


def _labels_record_set(base: str, manifest: Manifest) -> dict:
    types = schema.JSON_TYPES.get(manifest.dataset, {})
    json_set = f"{base}/files/{schema.META}"
    columns = {"key": "the sample key", "episode": "the unit that never crosses a train/test "
               "boundary (TAG: the video, Calandra: the object)"}
    columns.update({name: _label_description(name, vocab, types.get(name, "int64"))
                    for name, vocab in sorted(manifest.labels.items())})
    fields = [_field(f"{base}/labels/{name}", CROISSANT_TYPES.get(types.get(name, "string"), "sc:Text"),
                     {"fileSet": _ref(json_set), "extract": {"jsonPath": f"$.{name}"}}, text)
              for name, text in columns.items()]
    return _node("RecordSet", f"{base}/labels", key=_ref(f"{base}/labels/key"), field=fields,
                 description=f"the key, episode and labels of every sample of {base}, from its json")


def _split_nodes(manifest: Manifest) -> tuple[list[dict], list[dict]]:
    images = [f for f in manifest.fields if f in schema.IMAGE_FIELDS]
    members = [schema.META] + images
    distribution, record_sets = [], []
    for split_set, entry in sorted(manifest.split_sets.items()):
        for split, info in sorted(entry.splits.items()):
            base = f"{split_set}/{split}"
            objects = _file_objects(split_set, info)
            distribution += objects + _file_sets(base, members, [o["@id"] for o in objects])
            record_sets += _samples_record_sets(base, members, info.count)
            record_sets.append(_labels_record_set(base, manifest))
    return distribution, record_sets


def build_croissant(manifest: Manifest) -> dict:
    """The Croissant 1.1 document of a dataset folder, from its manifest alone."""
    dataset = manifest.dataset
    source = SOURCES.get(dataset, SOURCES["unknown"])
    distribution, record_sets = _split_nodes(manifest)
    splits = ", ".join(f"{s}/{p}" for s, e in sorted(manifest.split_sets.items())
                       for p in sorted(e.splits))
    doc = {
        "@context": CONTEXT, "@type": "sc:Dataset", "conformsTo": CONFORMS_TO,
        "name": source["pretty_name"],
        "description": (f"{source['pretty_name']}: WebDataset shards written by mvitac "
                        f"{manifest.tool_version} (shard format {manifest.format_version}"
                        f"), splits {splits}. " + " ".join(source["terms"])),
        "license": LICENCE_URLS.get(source["license"], source["license"]),
        "citeAs": source["bibtex"] or MVITAC_BIBTEX,
        "keywords": source["tags"],
        "version": f"{manifest.format_version}.0.0",
        "distribution": distribution, "recordSet": record_sets,
    }
    if dataset in HOMEPAGES:
        doc["url"] = HOMEPAGES[dataset]
    return doc


def write_croissant(dataset_dir: Path, manifest: Manifest) -> Path:
    """Write ``croissant.json`` beside the manifest (before it: the manifest is the commit
    record)."""
    path = Path(dataset_dir) / CROISSANT
    text = json.dumps(build_croissant(manifest), indent=1, ensure_ascii=False) + "\n"
    write_bytes_atomic(path, text.encode())
    return path
