"""``python -m dls_can`` runs the command line."""

import sys

from dls_can.cli import main

sys.exit(main())
