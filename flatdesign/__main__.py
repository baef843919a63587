"""``python -m flatdesign``: the command line, :func:`flatdesign.cli.main`; its exit status is the command's."""

import sys

from flatdesign.cli import main

sys.exit(main())
