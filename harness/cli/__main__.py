"""``python -m harness.cli``: the ``wgbench`` command."""

import sys

from harness.cli import main

sys.exit(main())
