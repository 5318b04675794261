"""``python -m jaxlips.cli``: the ``jaxlips`` command."""

import sys

from jaxlips.cli import main

sys.exit(main())
