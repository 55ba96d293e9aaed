"""Modules that moved when the package was grouped by responsibility keep working under their
old names, with a DeprecationWarning naming the new one (``import mvitac.encoders`` still loads
``mvitac.model.encoders``)."""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.util
import sys
import warnings

MOVED = {
    "mvitac.augment": "mvitac.model.augment",
    "mvitac.backbones": "mvitac.model.backbones",
    "mvitac.encoders": "mvitac.model.encoders",
    "mvitac.loss": "mvitac.model.loss",
    "mvitac.momentum": "mvitac.model.momentum",
    "mvitac.cli_errors": "mvitac.cli.errors",
    "mvitac.cli_options": "mvitac.cli.options",
    "mvitac.cli_reference": "mvitac.cli.reference",
    "mvitac.train.cli": "mvitac.cli.train",
    "mvitac.probe.cli": "mvitac.cli.probe",
    "mvitac.synthetic.cli": "mvitac.cli.synth",
    "mvitac.converters.cli": "mvitac.cli.convert",
    "mvitac.converters.cli_support": "mvitac.cli.convert_support",
    "mvitac.converters.tag.cli": "mvitac.cli.convert_tag",
    "mvitac.converters.calandra.cli": "mvitac.cli.convert_calandra",
    "mvitac.contact_sheet": "mvitac.shards.contact_sheet",
    "mvitac.distributed": "mvitac.runtime.distributed",
    "mvitac.seeding": "mvitac.runtime.seeding",
    "mvitac.provenance": "mvitac.report.provenance",
    "mvitac.report_ordering": "mvitac.report.ordering",
    "mvitac.published_splits": "mvitac.shards.published_splits",
    "mvitac.tasks": "mvitac.shards.tasks",
    "mvitac.worker_errors": "mvitac.errors",
    "mvitac.shards.urls": "mvitac.shards.model",
    "mvitac.converters.errors": "mvitac.errors",
}


class MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Answers an old module name with the module at its new place."""

    def find_spec(self, name, path=None, target=None):
        return importlib.util.spec_from_loader(name, self) if name in MOVED else None

    def create_module(self, spec):
        warnings.warn(f"{spec.name} is deprecated: import {MOVED[spec.name]}", DeprecationWarning,
                      stacklevel=2)
        return importlib.import_module(MOVED[spec.name])

    def exec_module(self, module):
        """The module at its new place has run already."""


def install() -> None:
    if not any(isinstance(f, MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(MovedModuleFinder())
