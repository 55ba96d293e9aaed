"""Training configurations as files: ``mvitac-train --config FILE`` reads YAML or JSON (a run
folder's ``config.json`` included), ``--print-config`` writes the YAML that it reads back.

A file holds the sections of ``TrainConfig`` (``data``, ``model``, ``objective``, ``optim``,
``run``), each with any of its fields; what it leaves out keeps its default. Every value is
checked as the command line checks it: its type (``check_types``), then the bounds and choices
of its option (``check_fields``). A key that names no field is an error that names it.
"""

from __future__ import annotations

import json
import typing
from pathlib import Path

from .. import __version__
from ..config_fields import check_fields, check_types
from ..errors import ConfigError
from .config import SECTIONS, TrainConfig, unknown_keys

HEADER = (f"# mvitac-train configuration (mvitac {__version__}); run it with "
          "'mvitac-train --config FILE', options given with it override the file\n")


def parse_config_text(text: str, where: str, as_json: bool = False) -> dict:
    """A config file's text → its mapping. JSON for ``.json`` files (YAML 1.1 would read
    ``1e-07`` as a string), else YAML; ConfigError naming ``where`` for anything else."""
    if as_json:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ConfigError(f"{where}: not JSON: {exc}") from None
    else:
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ConfigError(f"{where}: not YAML: {' '.join(str(exc).split())}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(f"{where}: holds a {type(data).__name__}, not the sections "
                          f"{', '.join(SECTIONS)}")
    return data


def _floats_from_strings(data: dict) -> dict:
    """YAML 1.1 reads ``lr: 1e-3`` (no dot) as a string: such a string in a float field is the
    number it spells (a non-finite one is then refused by ``check_fields``)."""
    out = {}
    for section, values in data.items():
        kind = SECTIONS[section]
        hints = typing.get_type_hints(kind)
        fixed = dict(values)
        for name, value in values.items():
            if isinstance(value, str) and float in (hints[name], *typing.get_args(hints[name])):
                try:
                    fixed[name] = float(value)
                except ValueError:
                    pass  # check_types names it
        out[section] = fixed
    return out


def config_from_mapping(data: dict, where: str) -> TrainConfig:
    """The ``TrainConfig`` a parsed file describes, every value checked; ConfigError naming the
    file and the first wrong key otherwise."""
    bad_sections = [s for s in SECTIONS if s in data and not isinstance(data[s], dict)]
    if bad_sections:
        raise ConfigError(f"{where}: {bad_sections[0]} must hold its fields (a mapping), not "
                          f"{data[bad_sections[0]]!r}")
    unknown = unknown_keys(data)
    if unknown:  # a field given at the top level is named with the section it belongs under
        sections = {name: section for section, kind in SECTIONS.items()
                    for name in kind.__dataclass_fields__}
        named = [f"{key} (under {sections[key]}:?)" if key in sections else key for key in unknown]
        raise ConfigError(f"{where}: unknown keys {', '.join(named)} (sections: {', '.join(SECTIONS)})")
    try:
        config = TrainConfig.from_dict(_floats_from_strings(data))
    except TypeError as exc:  # a dataclass refusing its arguments
        raise ConfigError(f"{where}: {exc}") from None
    for section in SECTIONS:
        check_types(getattr(config, section), ConfigError, f"{where}: {section}.")
        check_fields(getattr(config, section), ConfigError, f"{where}: {section}.")
    return config


def read_config_file(path: Path) -> TrainConfig:
    """``--config FILE``: YAML, or JSON for a ``.json`` name."""
    path = Path(path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read it ({exc})") from None
    data = parse_config_text(text, str(path), as_json=path.suffix.lower() == ".json")
    return config_from_mapping(data, str(path))


def config_text(config: TrainConfig) -> str:
    """``--print-config``: the whole configuration as YAML, in the layout ``--config`` reads."""
    import yaml

    plain = json.loads(json.dumps(config.to_dict()))  # tuples → lists: safe_dump knows these
    return HEADER + yaml.safe_dump(plain, sort_keys=False, default_flow_style=False,
                                   allow_unicode=True)
