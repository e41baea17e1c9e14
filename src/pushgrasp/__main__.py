import sys

from pushgrasp.cli import main

sys.exit(main())
