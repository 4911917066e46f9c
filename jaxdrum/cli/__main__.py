"""``python -m jaxdrum.cli``: the ``jaxdrum`` command."""

import sys

from . import main

sys.exit(main())
