"""`python -m fts_mj`: the `fts-mj` command line."""
import sys

from fts_mj.cli import main

sys.exit(main())
