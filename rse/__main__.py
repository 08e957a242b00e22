import sys

from rse.cli import main

sys.exit(main())
