"""A validation's outputs: validation.json (the interlock reads it), validation.md and PNG plots.

  paths = write_outputs(result, Path("runs/val"))    # ValidationOutputs: .json, .report, .plots
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from srarm_twin.core.jsonout import JsonRecord, dumps, table_cell, write_json  # noqa: E402
from srarm_twin.validate.interlock import record_digest  # noqa: E402
from srarm_twin.validate.checks import CHECKS  # noqa: E402
from srarm_twin.validate.core import ValidationResult, rerun_variant, to_record  # noqa: E402
from srarm_twin.validate.spreads import nominal_value  # noqa: E402
from srarm_twin.validate.sweep import loop_grid  # noqa: E402


@dataclass(frozen=True)
class ValidationOutputs(JsonRecord):
    """The files a validation wrote: validation.json, validation.md and the PNG plots."""

    json: Path
    report: Path
    plots: list[Path]


def write_outputs(result: ValidationResult, out: Path, *, plots: bool = True) -> ValidationOutputs:
    """Write validation.json, validation.md and (plots=True) the PNGs under out."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    record = json.loads(dumps(to_record(result), indent=None))
    record["digest"] = record_digest(record)   # of the content exactly as the interlock reads it back
    json_path = write_json(out / "validation.json", record)
    images: list[Path] = []
    if plots:
        images += plot_nominal(result, out)
        if result.sweep is not None:
            images += plot_envelopes(result, out)
            if result.worst_variant is not None:
                images += plot_worst(result, out)
        images += plot_margins(result, out)
    md = out / "validation.md"
    md.write_text(markdown(result, record, [p.name for p in images]))
    return ValidationOutputs(json_path, md, images)


def _nominal_margins(result: ValidationResult) -> list[tuple[str, dict[str, Any]]]:
    """(scope, margins) of each nominal run that has them."""
    return [(s, r.margins[0]) for s, r in result.results.items() if s.startswith("nominal/") and r.margins
            and r.margins[0]]


def _pm_gm(m: dict[str, Any]) -> tuple[float, ...]:
    """(phase margin deg, gain margin dB) to plot; one not finite ("inf", null) at 180° / 60 dB."""
    return tuple(float(m[k]) if isinstance(m[k], (int, float)) and math.isfinite(m[k]) else cap
                 for k, cap in (("phase_margin", 180.0), ("gain_margin", 60.0)))


def plot_envelopes(result: ValidationResult, out: Path) -> list[Path]:
    """envelopes.png: error and command over time, every variant of the sweep."""
    sweep = result.sweep
    t, e, u = sweep.traces["t"], sweep.traces["e"].astype(float), sweep.traces["u"].astype(float)
    worst = sweep.ids.index(result.worst_variant.id) if result.worst_variant is not None else None
    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), dpi=110, sharex=True)
    for ax, x, label in ((axes[0], e, "error r − y (V)"), (axes[1], u, "command u (V)")):
        ax.fill_between(t, x.min(axis=1), x.max(axis=1), color="tab:blue", alpha=0.18, lw=0, label="min–max")
        lo, hi = np.percentile(x, [5, 95], axis=1)
        ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.35, lw=0, label="5–95 %")
        ax.plot(t, np.median(x, axis=1), color="tab:blue", lw=0.8, label="median")
        if worst is not None:
            ax.plot(t, x[:, worst], color="tab:red", lw=0.7, label=f"worst variant #{result.worst_variant.id}")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    th = result.thresholds.steady_state
    axes[0].axhline(th, color="0.3", ls=":", lw=0.8)
    axes[0].axhline(-th, color="0.3", ls=":", lw=0.8, label=f"±{th:g} V steady-state threshold")
    axes[0].set_ylim(-max(1.0, 3 * th), max(1.0, 3 * th))
    axes[0].legend(loc="upper right", fontsize=7, ncol=3)
    axes[1].set_xlabel("time (s)")
    fig.suptitle(f"{sweep.scope}: {len(sweep.ids)} variants of {result.params.name} ({result.controller_name}); "
                 "error axis clipped", fontsize=10)
    return _save(fig, out / "envelopes.png")


def plot_worst(result: ValidationResult, out: Path) -> list[Path]:
    """worst.png: the worst variant's run at full rate (run again alone on a Twin)."""
    v = result.worst_variant
    run = rerun_variant(result, v)
    k = run.result.ticks
    t = np.arange(k) * result.period
    r = np.asarray(run.references[:k], dtype=float)
    y, u = run.recorder.y[:k, 0], run.recorder.u[:k, 0]
    fig, axes = plt.subplots(3, 1, figsize=(10, 7), dpi=110, sharex=True)
    axes[0].plot(t, r, color="0.35", ls="--", lw=1.0, label="reference r")
    axes[0].plot(t, y, color="tab:blue", lw=0.9, label="output y")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[1].plot(t, r - y, color="tab:red", lw=0.7)
    for s in (result.thresholds.steady_state, -result.thresholds.steady_state):
        axes[1].axhline(s, color="0.3", ls=":", lw=0.8)
    axes[2].plot(t, u, color="tab:green", lw=0.7)
    axes[2].set_xlabel("time (s)")
    for ax, label in zip(axes, ("position (V)", "error (V)", "command (V)")):
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    vals = ", ".join(f"{k}={_fmt(x)}" for k, x in v.values.items() if k != "sensor.seed")
    fig.suptitle(f"worst variant #{v.id}: {vals}", fontsize=7, wrap=True)
    return _save(fig, out / "worst.png")


def plot_nominal(result: ValidationResult, out: Path) -> list[Path]:
    """nominal.png: tracking and error of each scenario on the nominal twin."""
    scopes = [s for s in result.results if s.startswith("nominal/")]
    if not scopes:
        return []
    fig, axes = plt.subplots(len(scopes), 2, figsize=(11, 2.2 * len(scopes)), dpi=100, squeeze=False)
    th = result.thresholds.steady_state
    for row, scope in zip(axes, scopes):
        tr = result.results[scope].traces
        t, r, e = tr["t"], tr["r"].astype(float).ravel(), tr["e"][:, 0].astype(float)
        row[0].plot(t, r, color="0.35", ls="--", lw=0.9)
        row[0].plot(t, r - e, color="tab:blue", lw=0.8)
        row[0].set_ylabel(scope.split("/", 1)[1], fontsize=8)
        row[1].plot(t, e, color="tab:red", lw=0.6)
        for s in (th, -th):
            row[1].axhline(s, color="0.3", ls=":", lw=0.7)
        row[1].set_ylim(-max(1.0, 3 * th), max(1.0, 3 * th))
        for ax in row:
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    axes[0][0].set_title("reference (dashed) and output, V", fontsize=9)
    axes[0][1].set_title("error, V (clipped)", fontsize=9)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    return _save(fig, out / "nominal.png")


def plot_margins(result: ValidationResult, out: Path) -> list[Path]:
    """margins.png: Bode of L = C·P (nominal runs and every variant) and GM against PM."""
    w = loop_grid(result.period)
    curves = [(s, r.loop_response) for s, r in result.results.items() if r.loop_response is not None]
    if not curves:
        return []
    fig, (mag_ax, ph_ax, sc_ax) = plt.subplots(1, 3, figsize=(14, 4.2), dpi=100)
    for scope, resp in sorted(curves, key=lambda c: not c[0].startswith("sweep/")):  # variants underneath
        sweep = scope.startswith("sweep/")
        for row in resp:
            kw = dict(color="tab:blue", alpha=0.15, lw=0.5) if sweep else dict(lw=1.2)
            mag_ax.semilogx(w, 20 * np.log10(np.maximum(np.abs(row), 1e-12)), **kw)
            ph_ax.semilogx(w, np.degrees(np.unwrap(np.angle(row))), **kw)
        if not sweep:
            mag_ax.lines[-1].set_label(scope)
    mag_ax.legend(fontsize=6, loc="lower left")
    for ax, level, label in ((mag_ax, 0, "|L| (dB)"), (ph_ax, -180, "∠L (deg)")):
        ax.axhline(level, color="0.3", lw=0.8)
        ax.set(xlabel="ω (rad/s)", ylabel=label)
        ax.grid(alpha=0.3, which="both")
    sweep, th = result.sweep, result.thresholds
    points = [_pm_gm(m) for m in (sweep.margins or []) if m] if sweep is not None else []
    if points:
        sc_ax.scatter(*zip(*points), s=8, color="tab:blue", alpha=0.6, label="variants")
    for scope, m in _nominal_margins(result):
        sc_ax.scatter(*([x] for x in _pm_gm(m)), marker="*", s=90, label=scope, zorder=3, edgecolor="k",
                      linewidth=0.4)
    sc_ax.axvline(th.phase_margin, color="tab:red", ls=":", lw=0.8, label="nominal thresholds")
    sc_ax.axhline(th.gain_margin, color="tab:red", ls=":", lw=0.8)
    sc_ax.axvline(th.sweep_phase_margin, color="tab:orange", ls=":", lw=0.8, label="variant thresholds")
    sc_ax.axhline(th.sweep_gain_margin, color="tab:orange", ls=":", lw=0.8)
    sc_ax.set(xlabel="phase margin (deg)", ylabel="gain margin (dB)")
    sc_ax.legend(fontsize=6)
    sc_ax.grid(alpha=0.3)
    fig.suptitle("loop L = C(z)·P(z)·z^-d, converged controller, linearised twin", fontsize=10)
    return _save(fig, out / "margins.png")


def _save(fig, path: Path) -> list[Path]:
    """Lay out, write and close fig; [path]."""
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return [path]


def _fmt(x: Any) -> str:
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def markdown(result: ValidationResult, record: dict[str, Any], images: list[str]) -> str:
    """The readable report: verdict, failing checks, every check, spreads, margins, plots."""
    cfg = result.config
    lines = [f"# Validation of `{result.controller_name}` on `{result.params.name}`", ""]
    lines += [f"**{'PASSED' if result.passed else 'FAILED'}** — {sum(c.passed for c in result.checks)} of "
              f"{len(result.checks)} checks pass ({sum(not c.applicable for c in result.checks)} not applicable).", ""]
    if not result.passed:
        lines += ["Failing checks:", ""]
        for c in result.checks:
            if not c.passed:
                who = "" if c.worst_variant is None or c.worst_variant < 0 else f", worst variant #{c.worst_variant}"
                lines.append(f"- `{c.key}` ({CHECKS.get(c.name, c.name)}): {c.value:.4g} {c.unit} against "
                             f"{c.relation} {c.threshold:.4g}{who}; {c.failing_variants} of {c.variants} runs fail — "
                             f"{c.detail}")
        lines.append("")
    lines += [
        "| | |", "|---|---|",
        f"| controller | `{result.controller_name}`, config sha256 `{record['hashes']['controller_config'][:16]}…` |",
        f"| parameters | `{result.params.name}` ({cfg.params}), sha256 `{record['hashes']['params'][:16]}…` |",
        f"| rate | {cfg.rate:g} Hz |",
        f"| sweep | {len(result.variants)} variants × {cfg.sweep_duration:g} s of `{cfg.sweep_scenario}`, seed {cfg.seed}, "
        f"{record['sweep']['executor']}, {result.sweep_wall_time:.1f} s wall for all runs |",
        f"| command | `{cfg.command_line}` |", "",
        "The interlock (`srarm-twin hw run`) accepts this file only for exactly this controller, its "
        "config, this control rate and this parameter set (their sha256 above, in full in validation.json).", "",
    ]
    lines += ["## Checks", "", "| scope | check | verdict | worst value | threshold | worst variant | where |",
              "|---|---|---|---|---|---|---|"]
    for c in result.checks:
        shown = ("PASS" if c.passed else "**FAIL**", f"{c.value:.4g} {c.unit}".strip(),
                 f"{c.relation} {c.threshold:.4g} {c.unit}".strip()) if c.applicable else ("n/a", "—", "—")
        who = "nominal" if c.worst_variant == -1 else ("—" if c.worst_variant is None else f"#{c.worst_variant}")
        cells = [c.scope, c.name, *shown, who, c.detail]
        lines.append("| " + " | ".join(map(table_cell, cells)) + " |")
    lines.append("")
    if result.worst_variant is not None:
        v = result.worst_variant
        lines += [f"## Worst variant: #{v.id}", "",
                  "Chosen as the variant furthest past (or nearest to) its thresholds over the sweep's checks.", "",
                  "| parameter | value | nominal |", "|---|---|---|"]
        lines += [f"| {k} | {_fmt(x)} | {'0' if k == 'loop.delay' else _fmt(nominal_value(result.params, k))} |"
                  for k, x in v.values.items()] + [""]
    lines += ["## Robustness set", "",
              f"{len(result.variants)} variants drawn with numpy `default_rng([seed, id])`, seed {cfg.seed}; each "
              "variant also gets its own sensor-noise seed. Loop delay: the command reaches the amplifier that "
              "many whole ticks late.", "",
              "| parameter | spread | note |", "|---|---|---|"]
    lines += [f"| {name} | {s.describe()} | {s.note} |" for name, s in sorted(result.spreads.items())]
    lines += ["", "## Thresholds", "", "| threshold | value |", "|---|---|"]
    lines += [f"| {k} | {x} |" for k, x in result.thresholds.to_mapping().items()]
    lim = record["limits"]
    lines += ["", f"Soft limits {lim['soft']} rad, hard stops {lim['hard']} rad, command range ±{lim['command_range']:g} V, "
              f"slew {lim['slew']:g} V/s.", ""]
    lines += ["## Margins", "",
              "For the converged controller (AFIR: the final weights, adaptation frozen; PID: its gains) on the "
              "twin linearised by MuJoCo's `mjd_transitionFD` at rest at the final reference's angle, held there "
              "against gravity; discretised with a zero-order hold at the control period; loop delay as z^-d. "
              "Coulomb friction and backlash are left out of the linearisation; converters ideal.", "",
              "| run | angle (rad) | delay (ticks) | GM (dB) | PM (deg) | delay margin (ms) | max pole |",
              "|---|---|---|---|---|---|---|"]
    for scope, m in _nominal_margins(result):
        dm = m.get("delay_margin_s")
        lines.append(f"| {scope} | {m['angle_rad']:.3f} | {m['delay_ticks']} | {_fmt(m['gain_margin'])} | "
                     f"{_fmt(m['phase_margin'])} | {'—' if dm is None else f'{1e3 * dm:.1f}'} | "
                     f"{m['spectral_radius']:.5f} |")
    lines.append("")
    lines += [x for name in images for x in (f"![{name}]({name})", "")]
    lines += ["## Software", ""] + [f"- {k} {v}" for k, v in record["versions"].items()] + [""]
    return "\n".join(lines)
