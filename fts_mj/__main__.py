import sys

from fts_mj.cli import main

sys.exit(main())
