"""The bench's results and their table: `Row` (one figure over repeats), `Report`, `format_table`.

  row = Row("closed_loop.log_ratio", "ratio to bare mj_step", "×", (0.11, 0.12), target=(">=", 0.5))
  row.median, row.low, row.high, row.target_met
  print(format_table(report))
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Any

from srarm_twin.core.userinput import did_you_mean

__all__ = ["Report", "Row", "format_table"]

# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class Row:
    """One line of the table. values: one figure per repeat (empty when not measured).
    status: "ok", "not yet" (the feature does not exist) or "error" (it raised; see what).
    target: (">=" or "<=", bound) where the project has a target for the figure.
    command: the command line that measures this row again (`srarm-twin bench --json ...`)."""

    key: str
    label: str
    unit: str = ""
    values: tuple[float, ...] = ()
    what: str = ""
    status: str = "ok"
    target: tuple[str, float] | None = None
    command: str = ""

    def __post_init__(self) -> None:
        if self.status not in ("ok", "not yet", "error"):
            raise ValueError(f'Row.status must be "ok", "not yet" or "error", got {self.status!r}')
        object.__setattr__(self, "values", tuple(float(v) for v in self.values))
        if self.target is not None:
            op, bound = self.target
            if op not in (">=", "<="):
                raise ValueError(f'Row.target must be (">=" or "<=", number), got {self.target!r}')
            object.__setattr__(self, "target", (op, float(bound)))

    @property
    def median(self) -> float | None:
        return statistics.median(self.values) if self.values else None

    @property
    def low(self) -> float | None:
        return min(self.values) if self.values else None

    @property
    def high(self) -> float | None:
        return max(self.values) if self.values else None

    @property
    def target_met(self) -> bool | None:
        """Whether the median meets the target (None without a target or a figure)."""
        if self.target is None or self.median is None:
            return None
        op, bound = self.target
        return self.median >= bound if op == ">=" else self.median <= bound

    def to_dict(self) -> dict[str, Any]:
        return {"key": self.key, "label": self.label, "unit": self.unit, "median": self.median,
                "min": self.low, "max": self.high, "values": list(self.values), "what": self.what,
                "status": self.status, "target": list(self.target) if self.target else None,
                "target_met": self.target_met, "command": self.command}


@dataclass(frozen=True)
class Report:
    """What `run_benchmarks` measured: the machine and software (header) and the rows."""

    header: dict[str, str]
    rows: tuple[Row, ...]
    quick: bool
    wall_time: float

    def row(self, key: str) -> Row:
        for r in self.rows:
            if r.key == key:
                return r
        raise KeyError(f"no bench row {key!r}{did_you_mean(key, [r.key for r in self.rows])}")

    def to_dict(self) -> dict[str, Any]:
        return {"header": self.header, "quick": self.quick, "wall_time": self.wall_time,
                "rows": [r.to_dict() for r in self.rows]}



# --------------------------------------------------------------------------- the table
def _fmt(x: float | None) -> str:
    if x is None:
        return ""
    if x == 0 or not math.isfinite(x):
        return f"{x:g}"
    mag = abs(x)
    if x == int(x) and mag < 1e4:  # counts (overruns, ticks) and whole figures
        return f"{int(x)}"
    if mag >= 1e4:
        return f"{x:,.0f}"
    if mag >= 100:
        return f"{x:.0f}"
    if mag >= 10:
        return f"{x:.1f}"
    if mag >= 1:
        return f"{x:.2f}"
    return f"{x:.3g}"


def _target_text(row: Row) -> str:
    if row.target is None or row.median is None:
        return ""
    op, bound = row.target
    met = row.target_met
    if met:
        return f"target {op} {bound:g}: met"
    if op == ">=":
        return f"target {op} {bound:g}: not met ({row.median / bound:.0%} of it, {bound / row.median:.1f}× short)"
    return f"target {op} {bound:g}: not met ({row.median / bound:.1f}× over)"


def format_table(report: Report) -> str:
    """The table as text: label, median, min–max, unit, and what was measured (and targets)."""
    h = report.header
    lines = [
        f"srarm-twin bench{' --quick' if report.quick else ''}: medians over repeats, min–max beside; "
        f"{report.wall_time:.0f} s",
        f"  python {h['python']}, mujoco {h['mujoco']}, numpy {h['numpy']} (BLAS {h['blas']}; BLAS env: "
        f"{h['blas_env']}), {h['cpus']} CPUs, {h['machine']}",
        f"  preset {h['preset']}, scenario {h['scenario']}",
        "",
    ]
    table = [("", "median", "min – max", "unit", "what was measured")]
    for r in report.rows:
        if r.status != "ok":
            table.append((r.label, "—", "", "", f"{r.status}: {r.what}"))
            continue
        spread = f"{_fmt(r.low)} – {_fmt(r.high)}" if len(r.values) > 1 else ""
        what = r.what + (f"; {_target_text(r)}" if r.target else "")
        table.append((r.label, _fmt(r.median), spread, r.unit, what))
    widths = [max(len(row[i]) for row in table) for i in range(4)]
    for row in table:
        lines.append(f"{row[0]:<{widths[0]}}  {row[1]:>{widths[1]}}  {row[2]:^{widths[2]}}  "
                     f"{row[3]:<{widths[3]}}  {row[4]}".rstrip())
    return "\n".join(lines)

