"""``python -m raist``: the ``raist`` command (``raist benchmark`` starts its trainings so)."""

import sys

from raist.cli import main

sys.exit(main())
