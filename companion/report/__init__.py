"""`companion report`: one self-contained HTML page per log (figures embedded), and an index.

    collect   replay_log's observer: timeline bins, gaps, states, rests, fixes, Allan buffer
    allan     overlapping Allan deviation (IEEE Std 952, NIST SP 1065)
    build     replay (twice when the convergence plot needs interim fixes), then the figures
    figures   matplotlib (Agg) figures as PNG bytes; needs the [report] extra
    page      the HTML of one report and of the index

matplotlib is imported only when figures are drawn.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.config import Config


class ReportError(RuntimeError):
    """A report cannot be made (matplotlib missing, output not writable), in one line."""


def _need_matplotlib() -> None:
    try:
        import matplotlib  # noqa: F401
    except ImportError as exc:
        raise ReportError("the report needs matplotlib: pip install -e '.[report]'") from exc


def make_report(log: str | Path, cfg: Config, *, update_interval_s: float | None = None):
    """Replay the log and draw its figures: a companion.report.build.Report.

    Raises companion.wire.reader.TlogError for an unreadable log, ReportError without matplotlib."""
    _need_matplotlib()
    from companion.report.build import draw, gather

    report = gather(log, cfg, update_interval_s=update_interval_s)
    draw(report)
    return report


def write_report(report, out_html: str | Path | None = None, png_dir: str | Path | None = None) -> None:
    """Write the page (out_html) and/or the figures alone (png_dir/NAME.png)."""
    from companion.report.page import render

    if png_dir is not None:
        d = Path(png_dir)
        d.mkdir(parents=True, exist_ok=True)
        for name, data in report.figures.items():
            (d / f"{name}.png").write_bytes(data)
    if out_html is not None:
        out = Path(out_html)
        if out.parent and not out.parent.exists():
            out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(render(report), encoding="utf-8")


def page_names(logs: Sequence[Path]) -> list[str]:
    """A distinct, safe file stem per log (x, x-2, ... when two logs share a name)."""
    seen: dict[str, int] = {}
    out = []
    for p in logs:
        stem = re.sub(r"[^A-Za-z0-9._-]+", "_", p.stem) or "log"
        n = seen.get(stem, 0) + 1
        seen[stem] = n
        out.append(stem if n == 1 else f"{stem}-{n}")
    return out


def write_many(logs: Sequence[Path], cfg: Config, out_dir: str | Path, *, png_dir: str | Path | None = None,
               update_interval_s: float | None = None, progress=None) -> list[dict[str, Any]]:
    """One page per log in out_dir plus out_dir/index.html; a bad log gets its row with the error."""
    from companion.report.page import render_index, verdict_lines
    from companion.wire.reader import TlogError

    _need_matplotlib()
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    rows = []
    for log, stem in zip(logs, page_names(logs), strict=True):
        row: dict[str, Any] = {"log": str(log), "page": None, "error": None}
        try:
            report = make_report(log, cfg, update_interval_s=update_interval_s)
        except (TlogError, OSError, ValueError) as exc:
            row["error"] = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        else:
            write_report(report, out / f"{stem}.html", Path(png_dir) / stem if png_dir is not None else None)
            e = report.entries[report.judged] if report.judged is not None else None
            row.update(page=f"{stem}.html", fixes=len(report.entries),
                       valid=report.result.summary["valid_fixes"], verdict=verdict_lines(report)[0],
                       error_m=e.gnss.get("error_m") if e is not None and e.gnss is not None else None)
        rows.append(row)
        if progress is not None:
            progress.write(f"{log}: {row['error'] or row['page']}\n")
    (out / "index.html").write_text(render_index(rows), encoding="utf-8")
    return rows
