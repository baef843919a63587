import sys

from flatdesign.cli import main

sys.exit(main())
