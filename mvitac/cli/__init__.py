"""Every command line of mvitac (the only package that imports click): ``mvitac`` (``main``),
``mvitac-convert`` (``convert``), ``mvitac-train`` (``train``) and ``mvitac-probe`` (``probe``)."""


def main(argv: list[str] | None = None):
    """The ``mvitac`` command (imported late so that ``mvitac.cli.train`` loads only its own)."""
    from .main import main as mvitac_main

    return mvitac_main(argv)
