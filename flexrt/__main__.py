"""``python -m flexrt`` = the ``flexrt`` command."""

import sys

from flexrt.cli import main

sys.exit(main())
