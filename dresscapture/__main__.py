"""``python -m dresscapture`` runs the command line."""

import sys

from dresscapture.cli import main

sys.exit(main())
