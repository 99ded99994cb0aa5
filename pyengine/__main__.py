"""``python -m pyengine`` runs the ``duet`` command line."""

import sys

from pyengine.cli import main

sys.exit(main())
