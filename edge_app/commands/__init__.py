"""Subcommands of the edge-app CLI, one module each."""
