"""``python -m flatdesign.report``: see :mod:`flatdesign.report.build`."""

import sys

from flatdesign.report.build import main

sys.exit(main())
