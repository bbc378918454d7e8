#!/usr/bin/env python
"""Benchmark fts-mj (same as `fts-mj bench`): prints one JSON object."""
import sys

from fts_mj.cli import main

if __name__ == "__main__":
    sys.exit(main(["bench", *sys.argv[1:]]))
