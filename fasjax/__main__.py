import sys

from fasjax.cli import main

sys.exit(main())
