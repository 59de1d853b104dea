"""One module per ``ductpaint`` subcommand."""
