"""``python -m mvitac.train`` (and ``torchrun … -m mvitac.train``) = ``mvitac-train``."""

import sys

from ..cli.train import main

sys.exit(main())
