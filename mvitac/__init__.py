"""mvitac: visuo-tactile self-supervised learning, from raw datasets to the paper's tables."""

from ._moved import install as _install_moved_modules

__version__ = "0.1.0"
_install_moved_modules()
