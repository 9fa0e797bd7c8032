"""``python -m riplmi``."""

import sys

from riplmi.cli import main

sys.exit(main())
