import sys

from rse.cli import main

if __name__ == "__main__":  # subprocess envs re-import the main module
    sys.exit(main())
