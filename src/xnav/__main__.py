import sys

from xnav.cli import main

sys.exit(main())
