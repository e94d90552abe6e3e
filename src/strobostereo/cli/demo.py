"""``strobostereo demo``: the main job end to end on built-in data.

For now it calibrates OpenCV's 13 vendored sample pairs (tests/data/opencv_stereo_calib, 9×6,
nominal 25 mm squares) and writes DIR/calib.json and DIR/calib.html. (It will switch to the
digital twin once that exists.)
"""

from __future__ import annotations

import os
from pathlib import Path

import typer

from strobostereo.cli.app import app
from strobostereo.core.errors import InputError


def sample_boards_dir() -> Path:
    """The vendored OpenCV sample boards: repo checkout first, then ``$STROBOSTEREO_DATA``."""
    here = Path(__file__).resolve()
    candidates = [p / "tests" / "data" / "opencv_stereo_calib" for p in here.parents[:5]]
    env = os.environ.get("STROBOSTEREO_DATA")
    if env:
        candidates.append(Path(env) / "opencv_stereo_calib")
    for c in candidates:
        if (c / "left01.jpg").is_file():
            return c
    raise InputError("demo data", "OpenCV sample boards not found (expected tests/data/opencv_stereo_calib in the "
                                  "repository checkout, or $STROBOSTEREO_DATA/opencv_stereo_calib)")


@app.command("demo")
def demo_cmd(
    out: Path = typer.Option(Path("out/demo"), "-o", "--out", help="Output folder."),
    as_json: bool = typer.Option(False, "--json", help="Print the calibration as JSON on stdout."),
) -> None:
    """Run the main job on built-in data: calibrate the sample boards, write calib.json + calib.html."""
    from strobostereo.calibration.targets import Board
    from strobostereo.cli.calibrate import emit, run_calibration

    if out.exists() and not out.is_dir():
        raise InputError(str(out), "exists and is not a folder")
    result = run_calibration(sample_boards_dir(), Board("chessboard", 9, 6, 25.0))
    emit(result, out / "calib.json", out / "calib.html", as_json)
