"""The README is a contract: every command line it shows runs, as written, with exit code 0.

Edit :data:`README_COMMANDS` when the README changes: each command the README shows (exactly as
extracted, whitespace collapsed) maps to the command this test actually runs, a short equivalent
(``--duration 1`` for a long flight, ``--dry-run``, ``--help``) with its output in a temporary
directory, or to None (exempt: the test command itself). Entries run in table order, so a command
may read what an earlier one recorded. Placeholders: ``{tmp}`` (this test's temporary directory),
``{domain}`` (ROS_DOMAIN_ID 155; LOCALHOST discovery).

Extracted: lines of indented (4 spaces) and fenced code blocks that start with ``./scripts/`` (a
trailing ``# comment`` dropped, ``\\`` continuations joined) and every backticked ``./scripts/...``
span (table cells, prose). A README command missing from the table fails, naming it; so does a table
entry the README no longer shows, and so does a non-zero exit. Every ``scripts/`` file the README names
must be executable in git's index (mode 100755, ``git ls-files -s``): a fresh clone runs it as written.
Nothing may be written into the repository (``git status`` and the ignored run/result directories
unchanged).
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import time
from pathlib import Path

# ---------------------------------------------------------------------------------------------------------------
# README command (as the README shows it)  →  the command this test runs (None = exempt)
README_COMMANDS: dict[str, str | None] = {
    "./scripts/run.py --mode ea --period 20 --cycles 1":
        "./scripts/run.py --mode ea --period 20 --duration 1 --out {tmp}/graph_run --domain-id {domain}",
    "./scripts/test.sh": None,  # the test command itself
    "./scripts/run.py --real-time --control-period-steps 10 -p sensors.imu.rate_hz:=200 "
    "-p sensors.attitude.rate_hz:=200 --duration 60":  # lateness is bench.py's business, not a test's
        "./scripts/run.py --real-time --control-period-steps 10 -p sensors.imu.rate_hz:=200 "
        "-p sensors.attitude.rate_hz:=200 --duration 1 --max-late-fraction 1 --no-score "
        "--out {tmp}/real_time --domain-id {domain}",
    "./scripts/score.py runs/A [runs/B …] [--json] [--skip S]":
        "./scripts/score.py {tmp}/graph_run {tmp}/core_run --json --skip 0.1",
    "./scripts/plot.py runs/A [runs/B …]": "./scripts/plot.py {tmp}/graph_run {tmp}/core_run --out {tmp}/plots",
    "./scripts/repair.py RUN_OR_BAG [--json]": "./scripts/repair.py {tmp}/graph_run --json",
    "./scripts/set_mode.py ea|baseline [--domain-id N] [--namespace NS]": "./scripts/set_mode.py --help",
    "./scripts/replay.py runs/A --topics /imu /position /velocity /cmd":
        "./scripts/replay.py {tmp}/graph_run --topics /imu /position /velocity /cmd --out {tmp}/replay "
        "--domain-id {domain}",
    "./scripts/sweep.py": "./scripts/sweep.py --dry-run --out {tmp}/sweep --page {tmp}/sweep/results.md",
    "./scripts/sweep.py --study paper-length":
        "./scripts/sweep.py --study paper-length --dry-run --out {tmp}/paper_length --page {tmp}/paper_length.md",
    "./scripts/study.py": "./scripts/study.py --dry-run --out {tmp}/indi --page {tmp}/indi.md",
    "./scripts/study.py --study paradigms":
        "./scripts/study.py --study paradigms --dry-run --out {tmp}/paradigms --page {tmp}/paradigms.md",
    "./scripts/study.py --study paradigms --pages-only":
        "./scripts/study.py --study paradigms --pages-only --runs-csv results/paradigms/runs.csv "
        "--out {tmp}/pages/paradigms --page {tmp}/pages/paradigms.md",
    "./scripts/run.py --preset hummingbird --mode ea --period 20 --cycles 1":  # bit-identical to the graph
        "./scripts/run.py --preset hummingbird --mode ea --period 20 --duration 1 --backend core "
        "--out {tmp}/hummingbird",
    # the pages-only rebuilds read the committed CSVs and write into {tmp} (a page given: the README is left alone);
    # the results page's rebuild is ea_analysis/test/test_analysis_pages_only.py's (the same code as paper-length's)
    "./scripts/sweep.py --pages-only": "./scripts/sweep.py --pages-only --help",
    "./scripts/sweep.py --study paper-length --pages-only":
        "./scripts/sweep.py --study paper-length --pages-only --runs-csv results/paper_length/runs.csv "
        "--out {tmp}/pages/paper_length --page {tmp}/pages/paper_length.md",
    "./scripts/study.py --pages-only": "./scripts/study.py --pages-only --runs-csv results/indi/runs.csv "
                                       "--out {tmp}/pages/indi --page {tmp}/pages/indi.md",
    "./scripts/public_code.py": "./scripts/public_code.py --help",  # 140 s simulated: its page is committed
    "./scripts/claims.py": "./scripts/claims.py --dry-run --out {tmp}/claims --page {tmp}/claims.md",
    # its rebuild from the committed CSVs is test_analysis_claims.py's (the page and README block compared)
    "./scripts/claims.py --pages-only": "./scripts/claims.py --pages-only --help",
    "./scripts/freq.py": "./scripts/freq.py --velocities 2 --presets paper_text --laws lqr --out {tmp}/freq",
    "./scripts/layout_table.py --check README.md": "./scripts/layout_table.py --check README.md",
    "./scripts/record_to_bag.py RECORD.zip OUT_BAG": "./scripts/record_to_bag.py --help",  # see test_bringup_core_bag
    "./scripts/bench.py": "./scripts/bench.py --steps 200 --graph-repeats 0 --no-scoring --no-main-command",
    "./scripts/bench.py --rotorpy-python PATH --real-time-s 60 --markdown docs/speed.md":
        "./scripts/bench.py --steps 200 --graph-repeats 0 --no-scoring --no-main-command --markdown {tmp}/speed.md",
}
#: Run before the table: recordings the mapped commands read besides the README's own flight.
PREPARE = ("./scripts/run.py --backend core --duration 0.2 --out {tmp}/core_run",)
# ---------------------------------------------------------------------------------------------------------------

ROOT = Path(__file__).resolve().parents[4]
README = ROOT / "README.md"
DOMAIN = 155
#: Ignored directories the scripts write into by default (git status does not show files there).
IGNORED_OUTPUTS = ("runs", "results", "docs", "figures")

_FENCE = re.compile(r"^\s*(```|~~~)")
_INLINE = re.compile(r"`(\./scripts/[^`]+)`")
_COMMENT = re.compile(r"\s+#.*$")
_SCRIPT_NAME = re.compile(r"(?<![\w./-])(?:\./)?scripts/([\w.-]+\.(?:py|sh))")


def _normalize(command: str) -> str:
    return " ".join(command.replace("\\|", "|").split())


def readme_commands(text: str) -> list[str]:
    """The command lines the README shows, in order, each once (see the module docstring)."""
    found: list[str] = []
    in_fence = False
    pending = ""
    for line in text.splitlines():
        if _FENCE.match(line):
            in_fence = not in_fence
            continue
        if in_fence or line.startswith("    "):  # a fenced or an indented code block
            body = line.strip()
            body = body[2:] if body.startswith("$ ") else body
            if pending or body.startswith("./scripts/"):
                body = _COMMENT.sub("", body)
                if body.endswith("\\"):
                    pending += body[:-1] + " "
                    continue
                found.append(_normalize(pending + body))
                pending = ""
            continue
        found.extend(_normalize(m) for m in _INLINE.findall(line))
    return list(dict.fromkeys(found))


def readme_scripts(text: str) -> set[str]:
    """Every ``scripts/NAME.py|sh`` the README names."""
    return {f"scripts/{name}" for name in _SCRIPT_NAME.findall(text)}


def _snapshot() -> tuple[str, dict[str, float]]:
    """git status (untracked files listed one by one) and the files of the ignored output directories."""
    status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=all"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout
    files = {}
    for name in IGNORED_OUTPUTS:
        for path in (ROOT / name).rglob("*"):
            if path.is_file():
                files[str(path.relative_to(ROOT))] = path.stat().st_mtime
    return status, files


def _env() -> dict[str, str]:
    """The test runs in the set-up venv (scripts/test.sh bootstraps first): the scripts skip their bootstrap."""
    return dict(os.environ, ROS_DOMAIN_ID=str(DOMAIN), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                PYTHONUNBUFFERED="1", EA_BOOTSTRAPPED="1")


def test_extraction_finds_code_blocks_fences_and_table_cells() -> None:
    """The extractor on a small README of every form (its own check, independent of the real README)."""
    text = ("Intro\n\n    ./scripts/a.py --x 1     # a comment\n    ./scripts/b.sh\n\n"
            "```bash\n$ ./scripts/c.py --long \\\n    --more\n```\n\n"
            "| command | what |\n|---|---|\n| `./scripts/d.py ea\\|baseline [--n N]` | d |\n"
            "See `./scripts/a.py --x 1` and `scripts/e.py`.\n\n    u_k = formula\n")
    assert readme_commands(text) == ["./scripts/a.py --x 1", "./scripts/b.sh", "./scripts/c.py --long --more",
                                     "./scripts/d.py ea|baseline [--n N]"]
    assert readme_scripts(text) == {"scripts/a.py", "scripts/b.sh", "scripts/c.py", "scripts/d.py", "scripts/e.py"}


def test_every_script_the_readme_names_is_executable_in_git() -> None:
    named = readme_scripts(README.read_text())
    assert named, "the README names no script"
    listing = subprocess.run(["git", "ls-files", "-s", "scripts/"], cwd=ROOT, capture_output=True, text=True,
                             check=True).stdout
    modes = {line.split("\t", 1)[1]: line.split()[0] for line in listing.splitlines()}
    problems = [f"{name}: not in git" if name not in modes else f"{name}: git mode {modes[name]}, not 100755"
                for name in sorted(named) if modes.get(name) != "100755"]
    assert not problems, ("scripts the README names must be executable in git "
                          "(git update-index --chmod=+x FILE):\n  " + "\n  ".join(problems))


def test_every_readme_command_runs_as_written(tmp_path: Path) -> None:
    commands = readme_commands(README.read_text())
    assert commands, "no command found in the README"
    unmapped = [c for c in commands if c not in README_COMMANDS]
    assert not unmapped, ("README commands missing from README_COMMANDS in " + Path(__file__).name
                          + " (map each to a short equivalent, or None to exempt it):\n"
                          + "\n".join(f"  {c!r}" for c in unmapped))
    stale = [c for c in README_COMMANDS if c not in commands]
    assert not stale, "README_COMMANDS entries the README no longer shows (remove them):\n" + "\n".join(
        f"  {c!r}" for c in stale)
    for readme, command in README_COMMANDS.items():  # a short equivalent runs the same script
        if command is not None:
            assert shlex.split(command)[0] == shlex.split(readme)[0], (readme, command)

    before = _snapshot()
    failures, timings = [], []
    runs = [(None, c) for c in PREPARE] + [(r, c) for r, c in README_COMMANDS.items() if c is not None]
    for readme, template in runs:
        argv = shlex.split(template.format(tmp=tmp_path, domain=DOMAIN))
        start = time.monotonic()
        try:
            result = subprocess.run(argv, cwd=ROOT, env=_env(), capture_output=True, text=True, timeout=300)
        except (OSError, subprocess.TimeoutExpired) as err:  # e.g. not executable: PermissionError
            failures.append(f"{readme or 'prepare'!r}: ran {shlex.join(argv)!r}: {err}")
            continue
        timings.append(f"{Path(argv[0]).name} {time.monotonic() - start:.1f} s")
        if result.returncode != 0:
            failures.append(f"{readme or 'prepare'!r}: ran {shlex.join(argv)!r}: exit {result.returncode}\n"
                            f"{result.stderr[-1500:]}")
    after = _snapshot()
    assert not failures, "README commands that failed:\n" + "\n".join(failures)
    assert after[0] == before[0], f"git status changed:\nbefore:\n{before[0]}\nafter:\n{after[0]}"
    written = sorted(set(after[1].items()) - set(before[1].items()))
    assert not written, f"files written into the repository: {written}"
    print("\nREADME commands: " + ", ".join(timings))
