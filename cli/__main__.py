"""``python -m bmsdb_cli`` runs the CLI (the ``bmsdb`` script does the same)."""
import sys

from bmsdb_cli.main import main

sys.exit(main())
