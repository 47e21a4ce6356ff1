"""The thesis report: every experiment runs and every stated result gets a row with a verdict."""

from __future__ import annotations

from srarm_twin.thesis import EXPERIMENTS, reproduce_thesis


def test_report_has_a_row_per_claim_and_its_figures(tmp_path):
    chosen = tuple(e for e in EXPERIMENTS if e.key in ("sim-square", "lab-time-varying"))
    report = reproduce_thesis(tmp_path, experiments=chosen, duration=3.0, frames=False, progress=lambda _: None)
    text = report.read_text()
    for exp in chosen:
        assert f"thesis figs. {exp.figures}" in text
        assert (tmp_path / exp.key / "overview.png").is_file()
        assert (tmp_path / exp.key / "error_zoom.png").is_file()
        for claim in exp.claims:
            assert claim.thesis in text
    assert text.count("✅") + text.count("❌") == sum(len(e.claims) for e in chosen)
