"""CLI commands of this stage (registered on the shared app)."""

from strobostereo.cli.app import app  # noqa: F401
