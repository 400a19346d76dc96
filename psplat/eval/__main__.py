"""`python -m psplat.eval EXPORT_DIR ...` is the same as `python -m psplat.eval.cli`."""

import sys

from .cli import main

sys.exit(main())
