"""The typer application and the shared console/progress helpers every command module uses."""

from __future__ import annotations

import contextlib
from typing import Iterable, Iterator, TypeVar

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

app = typer.Typer(
    name="strobostereo",
    help="Strobo-stereoscopic on-machine 3D metrology for rotating parts.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
console = Console()
err_console = Console(stderr=True)

T = TypeVar("T")


@contextlib.contextmanager
def progress(transient: bool = True) -> Iterator[Progress]:
    """A rich progress bar on stderr (so ``--json`` stdout stays clean)."""
    with Progress(
        TextColumn("[progress.description]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=err_console,
        transient=transient,
    ) as p:
        yield p


def track(items: Iterable[T], description: str, total: int | None = None) -> Iterator[T]:
    """Iterate with a progress bar."""
    items = list(items) if total is None else items
    with progress() as p:
        task = p.add_task(description, total=total if total is not None else len(items))
        for it in items:
            yield it
            p.advance(task)


@app.callback()
def _root() -> None:
    """Strobo-stereoscopic on-machine 3D metrology for rotating parts.

    Pipeline: calibrate → plan → acquire / simulate → reconstruct → analyse (texture, form) → report.
    """
