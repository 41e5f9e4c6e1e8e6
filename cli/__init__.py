"""The bmsdb command line (installed as the ``bmsdb_cli`` package)."""
