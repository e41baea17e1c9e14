import sys

from pushgrasp.entry import main

if __name__ == "__main__":  # a spawned worker process imports this module again: it must not run main
    sys.exit(main())
