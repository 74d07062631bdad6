"""``python -m gcs.cli``: the ``droneshow`` command."""

import sys

from gcs.cli import main

sys.exit(main())
