"""Reproduce the thesis's experiments and judge each stated result with a check that can fail.

  report = reproduce_thesis(Path("runs/thesis"))      # -> runs/thesis/report.md
  outcome, data, verdicts = run_claims(EXPERIMENTS[4], out=Path("runs/x"))   # one experiment

e = r − y in V; full scale 10 V, so 0.1 V = 1 %. How each claim is read: the report and DIFFERENCES."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from controllers.afir import AFIRConfig, fir_output  # noqa: E402

from srarm_twin.experiments.experiment import RunConfig, RunOutcome, run_experiment  # noqa: E402
from srarm_twin.core.metrics import (ADAPTATION, FULL_SCALE, decreasing_trend, find_steps, hysteresis_crossings,  # noqa: E402
                      last40, rms, slew_rates, step_response)
from srarm_twin.logs.reader import load_run  # noqa: E402
from srarm_twin.core.jsonout import table_cell  # noqa: E402  (in __all__: the thesis report's cells)
from srarm_twin.core.stopsignals import RunInterrupted  # noqa: E402

BENCH = "lab-arm"  # the preset chapter 6 runs on unless reproduce_thesis is given another bench
ONE_PERCENT = FULL_SCALE / 100  # V
NEAR_ONE_PERCENT = (0.5 * ONE_PERCENT, 2.0 * ONE_PERCENT)  # V: "≈ 1 %" read as 0.5–2 % of full scale
LATE = ADAPTATION  # s: steady states of the converged controller are scored after it
SETTLE = 3.0  # s after a reference jump (at most half the time to the next) left out as transient
OVERSHOOT_LIMIT = 5.0  # % of the step: "no oscillations"
CROSSINGS_LIMIT = 2  # sign changes of e after an edge: one overshoot and its return, no ringing
CROSSING_BAND = 0.5 * ONE_PERCENT  # V: hysteresis of the sign-change count (noise is no crossing)
COMMAND_LIMIT = AFIRConfig.u_max  # V: the DAQ range and the controller's clamp
SLEW_LIMIT = AFIRConfig.slew_rate  # V/s: the controller's output limiter
SLEW_MARGIN = 0.8  # "no abrupt changes": the raw output's slew stays under 80 % of the limiter's
SIGNIFICANCE = 0.05  # one-sided p-value a fitted trend must beat
ONE_COUNT = 20.0 / 4096  # V: one count of the bench's 12-bit ±10 V card, the smallest change fig. 6.13 can show


@dataclass(frozen=True)
class RunData:
    """One logged run. t, r, y, e, u: (n,) s and V (u as written). raw: (n,) θ(k)ᵀx(k), V, before
    conditioning, recomputed from the logged weights (None without weights)."""

    t: np.ndarray
    r: np.ndarray
    y: np.ndarray
    e: np.ndarray
    u: np.ndarray
    raw: np.ndarray | None


@dataclass(frozen=True)
class Verdict:
    """What the twin gives (text), whether the claim holds (ok), and the headline number."""

    text: str
    ok: bool
    value: float = math.nan


Check = Callable[[dict[str, Any], RunData], Verdict]


@dataclass(frozen=True)
class Claim:
    """A result the thesis states, and the check that reads it off a run."""

    figure: str
    thesis: str
    check: Check
    reading: str = ""  # how the words were turned into a check, for the report


@dataclass(frozen=True)
class Experiment:
    """One thesis experiment: a scenario on a preset, its figures' claims, and notes for the report."""

    key: str
    title: str
    scenario: str
    preset: str
    figures: str
    claims: tuple[Claim, ...]
    zoom: float = 0.5  # V, half-height of the zoomed error plot
    notes: str = ""


# --------------------------------------------------------------------------- reading a run
def raw_output(weights: np.ndarray, error: np.ndarray) -> np.ndarray:
    """θ(k)ᵀx(k) per tick, V, from weights (n, N) and error (n,); x(k) = [e(k), …, e(k − N + 1)], zeros before."""
    n, taps = weights.shape
    padded = np.concatenate([np.zeros(taps - 1), error])
    x = np.lib.stride_tricks.sliding_window_view(padded, taps)[:, ::-1]  # (n, N), newest first
    return np.asarray(fir_output(weights, x[:n]))


def read_run(log_path: Path) -> RunData:
    """The arrays of a logged run that the checks read."""
    run = load_run(log_path)
    y = run["/srarm/measurement"]["volts"]
    n = len(y)
    r = run["/srarm/reference"]["volts"][:n]
    ctl = run.topics.get("/srarm/controller", {})
    raw = None
    if "weights" in ctl and np.ndim(ctl["weights"]) == 2 and "error" in ctl:
        raw = raw_output(np.asarray(ctl["weights"][:n], dtype=float), np.asarray(ctl["error"][:n], dtype=float))
    return RunData(run.time("/srarm/measurement"), r, y, r - y, run["/srarm/command"]["volts"][:n], raw)


def jumps(d: RunData) -> list[tuple[float, float]]:
    """The reference's jumps as (time s, s left out): the start when r(0) ≠ 0 and every change over
    5 % of its span, each for SETTLE s or half the time to the next jump, whichever is shorter."""
    span = float(np.ptp(d.r)) if d.r.size else 0.0
    times = [float(s.time) for s in find_steps(d.t, d.r, min_hold=0.0)]
    if span and abs(d.r[0]) > 0.05 * span:
        times.insert(0, float(d.t[0]))
    ends = [*times[1:], float(d.t[-1])]
    return [(a, min(SETTLE, (b - a) / 2)) for a, b in zip(times, ends)]


def settled(d: RunData) -> np.ndarray:
    """(n,) True outside the transient after each jump (`jumps`)."""
    mask = np.ones_like(d.t, dtype=bool)
    for at, length in jumps(d):
        mask &= ~((d.t >= at) & (d.t < at + length))
    return mask


def _pct(v: float) -> str:
    return f"{100 * v / FULL_SCALE:.2f} %"


def _in(band: tuple[float, float], v: float) -> bool:
    return band[0] <= v <= band[1]


def _steady(s: dict[str, Any], after: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """(segment end times s, |steady-state error| V) of the summary's constant segments after `after` s."""
    rows = [(seg["t_end"], abs(seg["error"])) for seg in s.get("steady_state", []) if seg["t_end"] > after]
    return np.array([a for a, _ in rows]), np.array([b for _, b in rows])


def _listing(values: np.ndarray) -> str:
    shown = [f"{v:.3f}" for v in values] if len(values) <= 8 else [
        *(f"{v:.3f}" for v in values[:3]), "…", *(f"{v:.3f}" for v in values[-3:])]
    return ", ".join(shown)


# --------------------------------------------------------------------------- checks
def steady_state_near_one_percent(s: dict[str, Any], _d: RunData) -> Verdict:
    """Every |steady-state error| after LATE s within 0.5–2 % of full scale."""
    _, late = _steady(s, LATE)
    if not late.size:
        return Verdict(f"no constant segment ends after {LATE:g} s", False)
    ok = bool(all(_in(NEAR_ONE_PERCENT, v) for v in late))
    return Verdict(f"|e| at the {late.size} segment ends after {LATE:g} s: {_listing(late)} V "
                   f"({_pct(late.min())}–{_pct(late.max())})", ok, float(np.median(late)))


def steady_state_decreasing(s: dict[str, Any], _d: RunData) -> Verdict:
    """Slope of |steady-state error| against time negative with one-sided p < SIGNIFICANCE, and a
    fitted fall of at least one 12-bit count over the run."""
    t_end, err = _steady(s)
    trend = decreasing_trend(t_end, err)
    if not math.isfinite(trend.p_decreasing):
        return Verdict(f"{trend.n} segment ends: too few to fit a trend", False)
    fall = -trend.slope * float(np.ptp(t_end))
    ok = trend.slope < 0 and trend.p_decreasing < SIGNIFICANCE and fall >= ONE_COUNT
    return Verdict(f"|e| at the {trend.n} segment ends: {_listing(err)} V; fitted slope "
                   f"{1e3 * trend.slope:+.3f} ± {1e3 * trend.stderr:.3f} mV/s (one-sided p = "
                   f"{trend.p_decreasing:.2g}), a fall of {1e3 * fall:.1f} mV over the run "
                   f"(one ADC count: {1e3 * ONE_COUNT:.1f} mV)", ok, trend.slope)


def errors_settle(s: dict[str, Any], d: RunData) -> Verdict:
    """After every edge the error enters and stays within 5 % of the step before the next edge."""
    steps = find_steps(d.t, d.r)
    if not steps:
        return Verdict("the reference has no steps", False)
    worst = max(step_response(d.t, d.y, st, band=0.05).settling_time for st in steps)
    ok = math.isfinite(worst)
    return Verdict(f"5 % settling time after each of the {len(steps)} edges: up to "
                   f"{worst:.2f} s" if ok else "an edge never settles within 5 % before the next", ok, worst)


def no_oscillations(s: dict[str, Any], d: RunData) -> Verdict:
    """Overshoot under OVERSHOOT_LIMIT % of the step and at most CROSSINGS_LIMIT sign changes
    of the error (hysteresis ±CROSSING_BAND) between each edge and the next."""
    steps = find_steps(d.t, d.r)
    if not steps:
        return Verdict("the reference has no steps", False)
    over = [step_response(d.t, d.y, st).overshoot for st in steps]
    cross = [hysteresis_crossings(d.e[(d.t >= st.time) & (d.t <= st.end)], CROSSING_BAND) for st in steps]
    worst = int(np.argmax(over))
    ok = max(over) < OVERSHOOT_LIMIT and max(cross) <= CROSSINGS_LIMIT
    return Verdict(f"overshoot after the {len(steps)} edges: max {max(over):.2f} % of the step (at "
                   f"{steps[worst].time:g} s), median {np.median(over):.2f} %; sign changes of e per edge "
                   f"(±{CROSSING_BAND:g} V): max {max(cross)}", ok, max(over))


def zoomed_error_near_one_percent(s: dict[str, Any], d: RunData) -> Verdict:
    """RMS error over the last 40 % within 0.5–2 % of full scale."""
    tail = d.e[last40(len(d.e))]
    v = rms(tail)
    return Verdict(f"RMS error over the last 40 % = {v:.3f} V ({_pct(v)}), max |e| "
                   f"{np.max(np.abs(tail)):.3f} V", _in(NEAR_ONE_PERCENT, v), v)


def _small_rms(limit: float) -> Check:
    def check(s: dict[str, Any], d: RunData) -> Verdict:
        v = s["rms_error_last40"]
        return Verdict(f"RMS error over the last 40 % = {v:.3f} V ({_pct(v)})", v <= limit, v)
    return check


def small_steady_state(s: dict[str, Any], _d: RunData) -> Verdict:
    """|steady-state error| after LATE s at most 2 % of full scale at every segment end."""
    _, late = _steady(s, LATE)
    if not late.size:
        return Verdict(f"no constant segment ends after {LATE:g} s", False)
    return Verdict(f"|e| at the {late.size} step ends after {LATE:g} s: up to {late.max():.3f} V "
                   f"({_pct(late.max())}), median {np.median(late):.3f} V", late.max() <= NEAR_ONE_PERCENT[1],
                   float(late.max()))


def within_tenth_of_a_volt(transients: tuple[tuple[float, float], ...]) -> Check:
    """Outside the transients (+ SETTLE s), max |e| in [0.05, 0.1] V (fills at least half of ±0.1 V)."""
    def check(s: dict[str, Any], d: RunData) -> Verdict:
        mask = np.ones_like(d.t, dtype=bool)
        for a, b in transients:
            mask &= ~((d.t >= a) & (d.t < b + SETTLE))
        if not mask.any():
            return Verdict("the run has no part outside the transients", False)
        peak = float(np.max(np.abs(d.e[mask])))
        lo, hi = float(np.min(d.e[mask])), float(np.max(d.e[mask]))
        left = ", ".join(f"{a:g}–{b + SETTLE:g}" for a, b in transients)
        return Verdict(f"e outside {left} s lies in [{lo:.3f}, {hi:.3f}] V", 0.5 * ONE_PERCENT <= peak <= ONE_PERCENT,
                       peak)
    return check


def raw_within_range(s: dict[str, Any], d: RunData) -> Verdict:
    """The raw output within ±10 V outside the transients after reference jumps."""
    if d.raw is None:
        return Verdict("cannot be checked: the log has no controller weights to recompute the raw output", False)
    mask = settled(d)
    steady = float(np.max(np.abs(d.raw[mask]))) if mask.any() else math.nan
    clamped = float(np.mean(np.abs(d.raw) > COMMAND_LIMIT))
    text = (f"raw θᵀx outside the transients: max |u| = {steady:.2f} V; over the whole run max "
            f"{np.max(np.abs(d.raw)):.1f} V, beyond ±{COMMAND_LIMIT:g} V {100 * clamped:.1f} % of the time")
    return Verdict(text, steady <= COMMAND_LIMIT, steady)


def raw_slew_below_limiter(s: dict[str, Any], d: RunData) -> Verdict:
    """The raw output's slew under SLEW_MARGIN of the limiter's, outside the transients after jumps."""
    if d.raw is None:
        return Verdict("cannot be checked: the log has no controller weights to recompute the raw output", False)
    mask = settled(d)
    rates = slew_rates(d.t, d.raw, float(np.median(np.diff(d.t))))
    v = float(np.max(rates[mask])) if mask.any() else math.nan
    limited = float(np.mean(rates > SLEW_LIMIT))
    return Verdict(f"raw θᵀx slew: max {v:.1f} V/s (limiter {SLEW_LIMIT:g} V/s, bound "
                   f"{SLEW_MARGIN * SLEW_LIMIT:g} V/s); limiter active {100 * limited:.2f} % of ticks",
                   v <= SLEW_MARGIN * SLEW_LIMIT, v)


def weights_converge(s: dict[str, Any], _d: RunData) -> Verdict:
    """The final weights' spread, std/|mean|, under 5 %."""
    if "weight_spread" not in s:
        return Verdict("no weights logged", False)
    w = s["final_weights"]
    return Verdict(f"final weights {min(w):.3f}…{max(w):.3f}, mean {s['weight_mean']:.3f}, spread std/mean = "
                   f"{100 * s['weight_spread']:.2f} %", s["weight_spread"] < 0.05, s["weight_spread"])


# --------------------------------------------------------------------------- the experiments
_RAW_RANGE = "raw θᵀx (before the clamp), outside the transient after each jump (3 s, at most half the time to the next)"
_BAND = "≈ 1 % read as 0.5–2 % of full scale"

EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment("sim-square", "Simulation: square wave (λ1 = 5, λ2 = 2)", "square", "thesis-square", "5.2–5.5", (
        Claim("5.2–5.3", "the output tracks the ±4 V, 20 s square wave; the error settles after each edge",
              errors_settle, "5 % settling time after every edge, finite before the next edge"),
        Claim("5.4", "the control input is bounded between ±10 V", raw_within_range, _RAW_RANGE),
        Claim("5.5", "the NLMS weights converge to approximately a single value", weights_converge,
              "spread of the final weights, std/mean < 5 %"),
    )),
    Experiment("sim-sine", "Simulation: sine (λ1 = 1.7, λ2 = 2.6)", "sine", "thesis-sine", "5.6–5.7", (
        Claim("5.6–5.7", "the output tracks 4 sin(2π·0.05 t); the error stays small", _small_rms(0.15),
              "the thesis gives no number: RMS over the last 40 % ≤ 1.5 % of full scale"),
        Claim("5.6", "control input within ±10 V", raw_within_range, _RAW_RANGE),
    )),
    Experiment("lab-sine", "Bench: sine on the lab arm", "sine", BENCH, "6.3–6.6", (
        Claim("6.4–6.5", "the tracking error is close to zero; zoomed, approximately 1 %",
              zoomed_error_near_one_percent, f"{_BAND}, on the RMS error over the last 40 %"),
        Claim("6.6", "no abrupt changes in the controller output", raw_slew_below_limiter,
              f"raw θᵀx slew ≤ {SLEW_MARGIN:g} × the {SLEW_LIMIT:g} V/s limiter's"),
    ), zoom=0.3),
    Experiment("lab-sampled-sine", "Bench: sampled sine on the lab arm", "sampled-sine", BENCH, "6.7–6.9", (
        Claim("6.8", "a small variation of the error around zero between the steps", small_steady_state,
              f"|steady-state error| ≤ 2 % of full scale at every step end after {LATE:g} s"),
        Claim("6.9", "control input within ±10 V", raw_within_range, _RAW_RANGE),
    ), zoom=0.3),
    Experiment("lab-square", "Bench: square wave on the lab arm", "square", BENCH, "6.10–6.14", (
        Claim("6.11", "no oscillations in the output", no_oscillations,
              f"overshoot < {OVERSHOOT_LIMIT:g} % of the step and ≤ {CROSSINGS_LIMIT} sign changes of e "
              "after every edge"),
        Claim("6.13", "the steady-state error is close to 1 %", steady_state_near_one_percent,
              f"{_BAND}, every segment end after {LATE:g} s"),
        Claim("6.13", "… and it decreases with time", steady_state_decreasing,
              f"least-squares slope of |e_ss| over the segment ends < 0 (one-sided p < {SIGNIFICANCE:g}), "
              "falling by at least one ADC count over the run"),
        Claim("6.14", "the control input is restricted to ±10 V (the clamp hides the edges' abrupt change)",
              raw_within_range, _RAW_RANGE),
        Claim("(5.5)", "the weights converge to approximately a single value (fig. 5.5's claim, on the bench)",
              weights_converge, "spread of the final weights, std/mean < 5 %"),
    ), zoom=0.3),
    Experiment("lab-time-varying", "Bench: time-varying reference on the lab arm", "time-varying", BENCH,
               "6.15–6.17", (
        Claim("6.16–6.17", "the steady-state error lies approximately between −0.1 and +0.1 V",
              within_tenth_of_a_volt(((0.0, 10.0), (60.0, 70.0))),
              "the thesis leaves out 0–10 s and 60–70 s (the abrupt changes); outside those, each "
              "extended by 3 s, max |e| within [0.05, 0.1] V"),
        Claim("6.15", "control input within ±10 V", raw_within_range, _RAW_RANGE),
    ), zoom=0.3, notes="The thesis shows this reference only as a figure; the scenario's formula is the "
                       "project's reading of it (`srarm-twin scenarios`), so the numbers depend on that reading."),
)

DIFFERENCES = """\
## Where the twin differs from the bench, and what cannot be checked

- The only measurement of the real SR-ARM is the thesis's own text and figures: `lab-arm`'s
  unknowns (gear, amplifier, motor winding, friction, sensor noise) were chosen so that chapter 6
  comes out as stated (see the preset's `[sources]`), so the bench rows test that calibration
  and the checks, not an independent recording.
- The figures are read from the text, not from the plots: "≈ 1 %" is a 0.5–2 % band, "small"
  (figs. 5.6–5.7, 6.8) has no number in the thesis and gets the bound named in its row.
- "No abrupt changes" and "within ±10 V" are judged on the controller's raw output θᵀx, before
  the clamp and the 50 V/s limiter; the command the DAQ writes meets both by construction.
- The potentiometer's "±1 % uncertainty" cannot be white noise of that size: through the FIR's
  taps, noise of σ = 4 mV already takes the raw output's slew to 52 V/s and σ = 10 mV to 110 V/s,
  against fig. 6.6 (`tools/calibrate_lab_arm.py --noise`); the twin's 2 mV is inside that bound,
  and the ±1 % is read as the pot's static tolerance, which does not show in e = r − y (the loop
  regulates what the pot reads).
- In the twin the square wave's steady-state error falls because the weights grow from θ(0) =
  randn towards α/(N(1 − γ)) = 2 each (time constant 1/(1 − γ) = 20 s), so the loop stiffens;
  the thesis states the fall without a cause, so this is the twin's explanation, not the bench's.
- The chapter-6 results fix ratios, not parts: the stall torque against the link's gravity
  moment, the link's no-load speed, the back-EMF damping. Another motor, gear and link with the
  same ratios would pass the same checks; the preset's `[sources]` says which figure bounds which.
- The sampled sine's "10 seconds per sample" and the time-varying reference's formula are
  readings of the text (see `srarm-twin scenarios`), so those rows depend on them.
"""


# --------------------------------------------------------------------------- running
def _zoom_plot(t: np.ndarray, e: np.ndarray, out: Path, *, half_height: float, title: str) -> Path:
    """The thesis's zoomed error figures (6.5, 6.11, 6.13, 6.17): the error at a scale that shows 1 %."""
    fig, ax = plt.subplots(figsize=(8, 3.2), dpi=110)
    ax.plot(t, e, color="tab:red", lw=0.8)
    for level in (-ONE_PERCENT, ONE_PERCENT):
        ax.axhline(level, color="0.5", lw=0.6, ls=":")
    ax.set(ylim=(-half_height, half_height), xlabel="time (s)", ylabel="error r − y (V)")
    ax.set_title(f"{title} — zoomed error (dotted: ±1 % of full scale)", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    path = out / "error_zoom.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def _keyframes(log_path: Path, out: Path) -> list[Path]:
    """A few rendered frames (`render.keyframe_times`), where the renderer is available."""
    try:
        from srarm_twin.render.run import render_keyframes
    except ImportError:
        return []
    try:
        return list(render_keyframes(log_path, out / "frames"))
    except Exception as exc:  # noqa: BLE001 - a report without frames beats no report
        print(f"  (key frames skipped: {exc})")
        return []


def run_claims(exp: Experiment, *, out: Path, seed: int = 0, duration: float | None = None,
               bench: str | None = None, plots: bool = True) -> tuple[RunOutcome, RunData, list[Verdict]]:
    """Run one experiment under out (bench replaces BENCH) and judge its claims; raises
    RunInterrupted on a stop signal, RuntimeError when it stopped early."""
    preset = bench if (bench is not None and exp.preset == BENCH) else exp.preset
    outcome = run_experiment(RunConfig(scenario=exp.scenario, params=preset, seed=seed, duration=duration,
                                       out=out, plots=plots))
    if outcome.result.signum:   # a stop signal ends the whole reproduction, not one experiment
        raise RunInterrupted(outcome.result.signum)
    if not outcome.result.completed:
        raise RuntimeError(f"{exp.key} stopped early: {outcome.result.detail}; see {outcome.out / 'summary.json'}")
    data = read_run(outcome.log_path)
    return outcome, data, [claim.check(outcome.summary, data) for claim in exp.claims]


def reproduce_thesis(out: Path, *, seed: int = 0, experiments: tuple[Experiment, ...] = EXPERIMENTS,
                     duration: float | None = None, frames: bool = True, bench: str | None = None,
                     progress: Callable[[str], None] = print) -> Path:
    """Run every experiment under out/<key>/, write out/report.md and return its path (bench: for chapter 6)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    sections, verdicts = [], []
    for exp in experiments:
        preset = bench if (bench is not None and exp.preset == BENCH) else exp.preset
        progress(f"{exp.key}: {exp.scenario} on {preset} (thesis figs. {exp.figures})")
        outcome, data, results = run_claims(exp, out=out / exp.key, seed=seed, duration=duration, bench=bench)
        zoom = _zoom_plot(data.t, data.e, outcome.out, half_height=exp.zoom, title=exp.title)
        shots = _keyframes(outcome.log_path, outcome.out) if frames else []
        lines = [f"## {exp.title} — thesis figs. {exp.figures}", "",
                 f"`srarm-twin run --scenario {exp.scenario} --preset {preset} --seed {seed} "
                 f"--out {exp.key}`", "",
                 "| fig. | the thesis says | read as | the twin gives | |", "|---|---|---|---|---|"]
        for claim, verdict in zip(exp.claims, results):
            verdicts.append(verdict.ok)
            lines.append(f"| {claim.figure} | {table_cell(claim.thesis)} | {table_cell(claim.reading)} | "
                         f"{table_cell(verdict.text)} | {'✅' if verdict.ok else '❌'} |")
        lines.append("")
        if exp.notes:
            lines += [exp.notes, ""]
        lines += [f"![overview]({exp.key}/overview.png)", "", f"![zoomed error]({exp.key}/{zoom.name})", ""]
        if shots:
            lines += [" ".join(f"![t]({p.relative_to(out)})" for p in shots), ""]
        sections.append("\n".join(lines))
    failed = len(verdicts) - sum(verdicts)
    header = [
        "# The thesis reproduced on the twin", "",
        "B. Shoaib, *Unified Method for the Stabilization and Tracking of Single Link Robotic Arm using "
        "Adaptive FIR filter*: chapter 5 (simulation, Simulink) on the thesis presets, chapter 6 (the bench) "
        f"on `{bench or BENCH}`, the twin of the bench. AFIR with the thesis's parameters: N = 10, α = 0.001, "
        f"γ = 0.99995, θ(0) = randn (seed {seed}), ±10 V, ±50 V/s, Ts = 1 ms. Errors in volts at the "
        "potentiometer scale (10 V = π rad); full scale 10 V, so 0.1 V = 1 %. Steady-state errors are the "
        "mean of the last 0.1 s of each constant segment; the last 40 % of a run starts at 60 % of its samples.",
        "",
        f"**{sum(verdicts)} of {len(verdicts)} stated results hold on the twin"
        + (f"; {failed} do not." if failed else ".") + "**", "",
    ]
    report = out / "report.md"
    report.write_text("\n".join(header + sections + [DIFFERENCES]))
    return report


__all__ = ["BENCH", "EXPERIMENTS", "Claim", "Experiment", "RunData", "Verdict", "raw_output", "read_run",
           "reproduce_thesis", "run_claims", "table_cell"]
