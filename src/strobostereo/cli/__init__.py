"""Command-line interface (typer + rich). One module per pipeline stage registers its commands."""
