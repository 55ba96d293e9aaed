"""``python -m mvitac.cli`` = ``mvitac``."""

from .main import main

main()
