"""``python -m mavferry`` runs the CLI."""

from mavferry.cli import main

main()
