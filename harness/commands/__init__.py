"""One module per ``shbench`` sub-command: ``add_parser`` + ``run``."""
