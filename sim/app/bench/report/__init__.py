"""`costaware bench report DIR`: the paper's tables and figures (Suh & Oh, Sec. IV-D) from a sweep's
``results.sqlite``, written as ``DIR/report.md`` and five small PNG figures.

:mod:`.tables` computes every number from the results file, :mod:`.floor` what J / T can reach on a
scenario, :mod:`.markdown` writes the text, :mod:`.figures` draws the figures and :mod:`.names` names and
colours the planners.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from sim.app.bench.report.figures import write_figures
from sim.app.bench.report.floor import jt_floor, loiter_check
from sim.app.bench.report.markdown import report_markdown
from sim.app.bench.report.tables import load_tables, margin

__all__ = ["bench_report", "jt_floor", "load_tables", "loiter_check", "margin"]


def bench_report(results_dir: str | Path, figures: bool = True) -> dict[str, Any]:
    """Write ``report.md`` and the PNG figures into ``results_dir``; return the paths and the tables."""
    d = Path(results_dir)
    tb = load_tables(d)
    made = write_figures(tb, d) if figures else []
    md = d / "report.md"
    md.write_text(report_markdown(tb, made))
    return {"report": str(md), "figures": [str(d / f) for f in made], "tables": tb}
