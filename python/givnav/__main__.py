import sys

from givnav.cli import main

sys.exit(main())
