"""``python -m impactid``: the same as the ``impactid`` command."""

import sys

from impactid.cli import main

sys.exit(main())
