"""The README's "A day at the bench", run as written on a fresh copy of the repository, against
the mystery bench (`twin://mystery`): every command succeeds and leaves what the next reads,
and calibration finds the mystery arm's undisclosed values within the intervals it reports.

The block runs in one bash process after the Use section's activation line, in a temporary
copy of the tracked files (no runs/, no lab-cal.toml: a fresh clone). Its `.venv` is this
interpreter's virtual environment: `.venv/bin/activate` there is the real activate script with
VIRTUAL_ENV naming it (a venv copied from elsewhere keeps its origin's path in that file).
Where no offscreen GL context can be made, the render command is left out and the test says so.
"""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from srarm_twin.experiments.mystery import MYSTERY_NAMES, mystery_values

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
ACTIVATE = "source .venv/bin/activate"


def section(text: str, heading: str) -> str:
    """The README text from `heading` (a whole line) to the next heading of the same or a higher
    level (lines inside ``` fences are code, not headings)."""
    level = len(heading.split(" ", 1)[0])
    lines = text.splitlines()
    start = lines.index(heading)
    fenced = False
    for i in range(start + 1, len(lines)):
        fenced ^= lines[i].startswith("```")
        marks = lines[i].split(" ", 1)[0]
        if not fenced and marks and set(marks) == {"#"} and len(marks) <= level:
            return "\n".join(lines[start:i])
    return "\n".join(lines[start:])


def fenced_block(text: str) -> str:
    """The first ``` fenced code block's body in text."""
    match = re.search(r"^```[a-z]*\n(.*?)^```", text, flags=re.S | re.M)
    assert match, "no fenced code block"
    return match.group(1)


def commands(block: str) -> list[str]:
    """The block's shell commands, comment lines dropped and backslash continuations joined."""
    out, current = [], ""
    for line in block.splitlines():
        if not current and (not line.strip() or line.lstrip().startswith("#")):
            continue
        current += line.rstrip()
        if current.endswith("\\"):
            current = current[:-1] + " "
            continue
        out.append(" ".join(current.split()))
        current = ""
    assert not current, f"a continuation runs off the end of the block: {current!r}"
    return out


def fresh_copy(dest: Path) -> None:
    """The repository's tracked files (as in this working tree) under dest, and a .venv whose
    activate script activates the interpreter running this test."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True).stdout
    for name in filter(None, files.decode().split("\0")):
        src = ROOT / name
        if src.is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dest / name)
    venv = Path(sys.prefix)
    activate = (venv / "bin" / "activate").read_text()
    activate = re.sub(r'^VIRTUAL_ENV=.*$', f"VIRTUAL_ENV={shlex.quote(str(venv))}", activate, count=1, flags=re.M)
    (dest / ".venv" / "bin").mkdir(parents=True)
    (dest / ".venv" / "bin" / "activate").write_text(activate)


def gl_problem() -> str | None:
    from srarm_twin.render.gl import GLUnavailableError, open_gl_context

    try:
        open_gl_context(8, 8).free()
    except GLUnavailableError as exc:
        return str(exc)
    return None


def test_readme_activates_once_at_the_top_of_use() -> None:
    use = section(README.read_text(), "## Use")
    first = next(line.strip() for line in use.splitlines() if line.startswith("    "))
    assert first.startswith(ACTIVATE), f"the Use section's first command should be {ACTIVATE!r}, is {first!r}"
    assert "prefix is left out" not in README.read_text()


def test_bench_day_block_parses_into_the_steps() -> None:
    cmds = commands(fenced_block(section(README.read_text(), "### A day at the bench")))
    verbs = [" ".join(c.split()[1:3]) if c.startswith("srarm-twin hw") else c.split()[1] for c in cmds]
    assert all(c.startswith("srarm-twin ") for c in cmds), cmds
    # record → calibrate → compare → validate → hw run → render, in that order
    steps = iter(verbs)
    for verb in ("hw run", "calibrate", "compare", "validate", "hw run", "render"):
        assert verb in steps, f"{verb!r} missing or out of order in {verbs}"
    written = set()
    for c in cmds:
        args = c.split()
        outs = {args[i + 1] for i, a in enumerate(args[:-1]) if a in ("--out", "-o")}
        read = [a for a in args[2:] if a.endswith((".mcap", ".json", ".toml")) and a not in outs]
        for path in read:
            shipped = not path.startswith("runs/") and (ROOT / path).is_file()  # a file of the repository
            assert shipped or path in written or any(path.startswith(w + "/") for w in written), (
                f"{c!r} reads {path}, which no earlier command of the block writes and the repository does not hold")
        written |= outs


@pytest.mark.slow
def test_bench_day_runs_as_written_and_calibration_finds_the_mystery_arm(tmp_path) -> None:
    text = README.read_text()
    cmds = commands(fenced_block(section(text, "### A day at the bench")))
    skipped = []
    problem = gl_problem()
    if problem:
        skipped = [c for c in cmds if c.startswith("srarm-twin render")]
        cmds = [c for c in cmds if c not in skipped]
    fresh_copy(tmp_path)
    script = ["set -euo pipefail", ACTIVATE, 'test "$(command -v srarm-twin)" = "$VIRTUAL_ENV/bin/srarm-twin"']
    for c in cmds:
        script += [f"echo {shlex.quote('>>> ' + c)}", c]
    env = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    proc = subprocess.run(["bash", "-c", "\n".join(script)], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=900)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, f"the bench day stopped (exit {proc.returncode}):\n{out[-4000:]}"

    # the mystery arm's values, against what calibrate reports
    seeds = {int(m or 0) for m in re.findall(r"twin://mystery(?:\?seed=(\d+))?", text)}
    assert len(seeds) == 1, f"the block should use one mystery bench, uses seeds {seeds}"
    truth = mystery_values(seeds.pop())
    cal = next(tmp_path.glob("*.report/report.json"))
    fitted = {p["name"]: p for p in json.loads(cal.read_text())["parameters"]}
    assert set(MYSTERY_NAMES) <= set(fitted), f"the block fits {sorted(fitted)}, the mystery arm moved {MYSTERY_NAMES}"
    for name in MYSTERY_NAMES:
        p = fitted[name]
        assert p["identifiable"], (name, p)
        assert abs(p["start"] - truth[name]) > 3 * p["ci95"], f"{name}: nothing to find ({p}, true {truth[name]})"
        assert abs(p["value"] - truth[name]) <= p["ci95"], f"{name}: {p['value']} ± {p['ci95']}, true {truth[name]}"

    # each run did what it says: validations passed, the bench runs completed, the twin predicts the bench
    for folder in ("runs/val-lab", "runs/val"):
        assert json.loads((tmp_path / folder / "validation.json").read_text())["passed"] is True
    for folder in ("runs/hw-step", "runs/hw-sine", "runs/hw-square"):
        summary = json.loads((tmp_path / folder / "summary.json").read_text())
        assert summary["stop"]["reason"] == "completed" and summary["hardware"]["interlock"] == "passed", folder
    compare = json.loads((tmp_path / "runs/cmp/compare.json").read_text())
    assert compare["metrics"]["angle"]["fit"] > 95.0, compare["metrics"]["angle"]
    if not skipped:
        assert (tmp_path / "hw.mp4").stat().st_size > 10_000
    else:
        pytest.skip(f"ran all but {skipped}: {problem}")
