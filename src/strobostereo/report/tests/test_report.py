"""Report base (template, embedded figures) and the calibration report."""

import base64

import numpy as np

from strobostereo.calibration.stereo import calibrate
from strobostereo.calibration.synthetic import default_rig, synthetic_detections, visible_poses
from strobostereo.calibration.targets import Board, Detection
from strobostereo.report import Section, Table, figure, new_figure, render_report
from strobostereo.report.calibration import calibration_report, view_table


def test_base_report_embeds_png_and_escapes_text(tmp_path):
    fig, ax = new_figure()
    ax.plot([0, 1], [1, 0])
    f = figure(fig, "a line")
    assert f.uri.startswith("data:image/png;base64,")
    assert base64.b64decode(f.uri.split(",", 1)[1])[:8] == b"\x89PNG\r\n\x1a\n"
    p = render_report(tmp_path / "r.html", "T", [Section("S <b>", "x < y", table=Table(["a", "b"], [[1, 2]], [True]),
                                                          figures=[f])])
    html = p.read_text()
    assert "S &lt;b&gt;" in html and "x &lt; y" in html and 'class="bad"' in html and f.uri in html


def test_calibration_report_marks_rejected_view(tmp_path):
    board = Board("chessboard", 9, 6, 20.0)
    left, right, R, T = default_rig(dist=[-0.1, 0.05, 0, 0, 0])
    rng = np.random.default_rng(1)
    dets = synthetic_detections(board, left, right, R, T, visible_poses(board, left, right, R, T, 7, rng), 0.1, rng)
    d = dets[3]
    dets[3] = type(d)(d.name, d.left, Detection(d.right.ids, d.right.corners_px + rng.normal(0, 2, (54, 2)), "x"))
    dets[5] = type(d)(dets[5].name, None, dets[5].right)
    res = calibrate(dets, left.image_size, board)
    t = view_table(res)
    status = {row[0]: row[3] for row in t.rows}
    assert status["03"].startswith("rejected: reprojection RMS") and status["05"].startswith("rejected: board not found")
    assert sum(t.bad) == 2
    html = calibration_report(res, tmp_path / "calib.html").read_text()
    assert html.count("data:image/png;base64,") == 5
    for title in ("Per-view reprojection error", "Corner coverage", "Residuals", "Board poses", "Parameters"):
        assert title in html
