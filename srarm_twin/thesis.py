"""Reproduce the thesis's experiments and write a report of each figure beside its stated result.

  report = reproduce_thesis(Path("runs/thesis"))      # -> runs/thesis/report.md

Chapter 5 (simulation) runs on the thesis presets; chapter 6 (the bench) on `lab-arm`, the
twin of the bench. Every run is an ordinary `run_experiment` with its log, summary and
plots in its own folder; the report quotes the thesis and puts the twin's figure next to it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from .experiment import RunConfig, RunOutcome, run_experiment  # noqa: E402
from .stopsignals import RunInterrupted  # noqa: E402
from .reader import load_run  # noqa: E402

Check = Callable[[dict[str, Any], np.ndarray, np.ndarray], tuple[str, bool]]
"""(summary, t (n,) s, e (n,) V) -> (what the twin gives, whether it matches the thesis)."""


@dataclass(frozen=True)
class Claim:
    """A result the thesis states, and how to read it off a run's summary."""

    figure: str
    thesis: str
    check: Check


@dataclass(frozen=True)
class Experiment:
    """One thesis experiment: a scenario on a preset, with the claims its figures make."""

    key: str
    title: str
    scenario: str
    preset: str
    figures: str
    claims: tuple[Claim, ...]
    zoom: float = 0.5  # V, half-height of the zoomed error plot


def _late_steady_state(s: dict[str, Any], after: float = 40.0) -> list[float]:
    return [abs(seg["error"]) for seg in s.get("steady_state", []) if seg["t_end"] > after]


ONE_COUNT = 20.0 / 4096  # V, one 12-bit ±10 V converter count


def _ss_check(limit: float) -> Check:
    def check(s, _t, _e):
        late = _late_steady_state(s)
        if not late:
            return "no constant segments after 40 s", False
        half = len(late) // 2
        # growing: the later half's mean exceeds the earlier half's by more than one ADC count
        growing = len(late) > 1 and np.mean(late[half:]) > np.mean(late[:half]) + ONE_COUNT
        shown = late if len(late) <= 8 else [*late[:3], None, *late[-3:]]
        values = ", ".join("…" if v is None else f"{v:.3f}" for v in shown)
        text = (f"|e| at the {len(late)} segment ends after 40 s: {values} V "
                f"(max {100 * max(late) / s['full_scale']:.2f} % of full scale, "
                f"{'growing' if growing else 'not growing'})")
        return text, max(late) <= limit and not growing
    return check


def _limits(s, _t, _e):
    text = f"max |u| = {s['max_abs_command']:.2f} V, max slew = {s['max_slew']:.1f} V/s"
    return text, s["max_abs_command"] <= 10.0 + 1e-9 and s["max_slew"] <= 50.0 + 1e-6


def _weights(s, _t, _e):
    if "weight_spread" not in s:
        return "no weights logged", False
    text = f"final weights mean {s['weight_mean']:.3f}, spread std/mean = {100 * s['weight_spread']:.2f} %"
    return text, s["weight_spread"] < 0.05


def _rms_last40(limit: float) -> Check:
    def check(s, _t, _e):
        v = s["rms_error_last40"]
        return f"RMS error over the last 40 % = {v:.3f} V ({100 * v / s['full_scale']:.2f} % of full scale)", v <= limit
    return check


def _band_outside_changes(limit: float, changes: tuple[float, ...], settle: float = 3.0) -> Check:
    """max |e| over the slowly varying parts: all but `settle` s after each abrupt change."""
    def check(_s, t, e):
        mask = np.ones_like(t, dtype=bool)
        for c in changes:
            mask &= ~((t >= c) & (t < c + settle))
        if not mask.any():
            return "the run has no slowly varying part", False
        v = float(np.max(np.abs(e[mask])))
        lo, hi = float(np.min(e[mask])), float(np.max(e[mask]))
        return (f"error outside {settle:g} s after each abrupt change (at {', '.join(f'{c:g}' for c in changes)} s) "
                f"lies in [{lo:.3f}, {hi:.3f}] V"), v <= limit
    return check


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("sim-square", "Simulation: square wave (λ1 = 5, λ2 = 2)", "square", "thesis-square", "5.2–5.5", (
        Claim("5.2–5.3", "the output tracks the ±4 V, 20 s square wave; the error settles after each edge",
              _ss_check(0.15)),
        Claim("5.4", "the control input is bounded between ±10 V (and slew-limited to 50 V/s)", _limits),
        Claim("5.5", "the NLMS weights converge to approximately a single value", _weights),
    )),
    Experiment("sim-sine", "Simulation: sine (λ1 = 1.7, λ2 = 2.6)", "sine", "thesis-sine", "5.6–5.7", (
        Claim("5.6–5.7", "the output tracks 4 sin(2π·0.05 t); the error stays small", _rms_last40(0.15)),
        Claim("5.6", "control input within ±10 V", _limits),
    )),
    Experiment("lab-sine", "Bench: sine on the lab arm", "sine", "lab-arm", "6.3–6.6", (
        Claim("6.4–6.5", "the tracking error is close to zero; zoomed, approximately 1 %", _rms_last40(0.15)),
        Claim("6.6", "no abrupt changes in the controller output", _limits),
    )),
    Experiment("lab-sampled-sine", "Bench: sampled sine on the lab arm", "sampled-sine", "lab-arm", "6.7–6.9", (
        Claim("6.8", "a small variation of the error around zero between the steps", _ss_check(0.15)),
        Claim("6.9", "control input within ±10 V", _limits),
    )),
    Experiment("lab-square", "Bench: square wave on the lab arm", "square", "lab-arm", "6.10–6.14", (
        Claim("6.11–6.13", "no oscillations; the steady-state error is close to 1 % and decreases with time",
              _ss_check(0.15)),
        Claim("6.14", "the control input is restricted to ±10 V", _limits),
    )),
    Experiment("lab-time-varying", "Bench: time-varying reference on the lab arm", "time-varying", "lab-arm",
               "6.15–6.17", (
        Claim("6.16–6.17", "the steady-state error lies approximately between −0.1 and +0.1 V", _band_outside_changes(0.15, (0.0, 5.0, 60.0, 65.0, 70.0))),
        Claim("6.15", "control input within ±10 V", _limits),
    )),
)


def _error_series(log_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(t, e = r - y) of a logged run, s and V."""
    run = load_run(log_path)
    y = run["/srarm/measurement"]["volts"]
    return run.time("/srarm/measurement"), run["/srarm/reference"]["volts"][: len(y)] - y


def _zoom_plot(t: np.ndarray, e: np.ndarray, out: Path, *, half_height: float, title: str) -> Path:
    """The thesis's zoomed error figures (6.5, 6.11, 6.13, 6.17): the error at a scale that shows 1 %."""
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
    ax.plot(t, e, color="tab:red", lw=0.8)
    for level in (-0.1, 0.1):
        ax.axhline(level, color="0.5", lw=0.6, ls=":")
    ax.set_ylim(-half_height, half_height)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("error r − y (V)")
    ax.set_title(f"{title} — zoomed error (dotted: ±1 % of full scale)", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "error_zoom.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def _keyframes(log_path: Path, out: Path) -> list[Path]:
    """A few rendered frames of the run, where the renderer is available."""
    try:
        from .render import render_keyframes
    except ImportError:
        return []
    try:
        return list(render_keyframes(log_path, out / "frames", times=[1.0, 10.5, 20.5, 60.0]))
    except Exception as exc:  # noqa: BLE001 - a report without frames beats no report
        print(f"  (key frames skipped: {exc})")
        return []


def reproduce_thesis(out: Path, *, seed: int = 0, experiments: tuple[Experiment, ...] = EXPERIMENTS,
                     duration: float | None = None, frames: bool = True,
                     progress: Callable[[str], None] = print) -> Path:
    """Run every experiment under out/<key>/ and write out/report.md; returns the report's path."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections, verdicts = [], []
    for exp in experiments:
        progress(f"{exp.key}: {exp.scenario} on {exp.preset} (thesis figs. {exp.figures})")
        outcome: RunOutcome = run_experiment(RunConfig(scenario=exp.scenario, params=exp.preset, seed=seed,
                                                       duration=duration, out=out / exp.key))
        if outcome.result.signum:   # a stop signal ends the whole reproduction, not one experiment
            raise RunInterrupted(outcome.result.signum)
        if not outcome.result.completed:
            raise RuntimeError(f"{exp.key} stopped early: {outcome.result.detail}; see {outcome.out / 'summary.json'}")
        t, e = _error_series(outcome.log_path)
        zoom = _zoom_plot(t, e, outcome.out, half_height=exp.zoom, title=exp.title)
        shots = _keyframes(outcome.log_path, outcome.out) if frames else []
        lines = [f"## {exp.title} — thesis figs. {exp.figures}", "",
                 f"`srarm-twin run --scenario {exp.scenario} --preset {exp.preset} --seed {seed} "
                 f"--out {exp.key}`", "",
                 "| fig. | the thesis says | the twin gives | |", "|---|---|---|---|"]
        for claim in exp.claims:
            text, ok = claim.check(outcome.summary, t, e)
            verdicts.append(ok)
            lines.append(f"| {claim.figure} | {claim.thesis} | {text} | {'✅' if ok else '❌'} |")
        lines += ["", f"![overview]({exp.key}/overview.png)", "", f"![zoomed error]({exp.key}/{zoom.name})", ""]
        if shots:
            lines += [" ".join(f"![t]({p.relative_to(out)})" for p in shots), ""]
        sections.append("\n".join(lines))
    header = [
        "# The thesis reproduced on the twin", "",
        "B. Shoaib, *Unified Method for the Stabilization and Tracking of Single Link Robotic Arm using "
        "Adaptive FIR filter*: chapter 5 (simulation, Simulink) on the thesis presets, chapter 6 (the bench) "
        "on `lab-arm`, the twin of the bench. AFIR with the thesis's parameters: N = 10, α = 0.001, "
        f"γ = 0.99995, θ(0) = randn (seed {seed}), ±10 V, ±50 V/s, Ts = 1 ms. Errors in volts at the "
        "potentiometer scale (10 V = π rad); full scale 10 V, so 0.1 V = 1 %. Steady-state errors are the "
        "mean of the last 0.1 s of each constant segment.", "",
        f"**{sum(verdicts)} of {len(verdicts)} stated results reproduced.**", "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(header + sections) + "\n")
    return report


__all__ = ["EXPERIMENTS", "Claim", "Experiment", "reproduce_thesis"]
