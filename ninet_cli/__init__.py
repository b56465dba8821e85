"""ninet's command line: one thin Typer module per command over the ``ninet`` library."""
