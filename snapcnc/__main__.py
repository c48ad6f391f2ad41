import sys

from snapcnc.cli import main

sys.exit(main())
