"""What a generated page says of the flights behind it, and the ``--pages-only`` rebuilds from a committed CSV.

Every page of a sweep or study (:mod:`ea_analysis.sweep_page`, :mod:`ea_analysis.indi_page`) is a function
of its per-flight rows, and of a few facts of the invocation that flew them (:data:`INVOCATION_SETTINGS`:
the runner and the wall time), which a rebuild takes from the ``summary.json`` beside the CSV
(:func:`load_rebuild_source`) and marks with :data:`REBUILT_SETTING`. :func:`flight_provenance` writes
those lines of a page's 'What was flown'. ROS-free, flies nothing.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import NamedTuple

from ea_analysis.prose import check_block
from ea_analysis.run_rows import RunRow, read_runs_csv

Printer = Callable[[str], None]
"""Where a command's progress lines go (print, or a list's append in the tests)."""

Settings = dict[str, str | int]
"""The 'What was flown' lines of a page: setting → value (also the ``settings`` of its summary.json)."""

Invocation = dict[str, str]
"""Facts of the invocation that flew (or rescored, or rebuilt) the rows: :data:`INVOCATION_SETTINGS` and, for a
rebuild, :data:`REBUILT_SETTING`."""

#: Settings of the page that describe the invocation that flew (or rescored) the runs, not the runs themselves:
#: a pages-only rebuild takes them from that invocation's summary.json.
INVOCATION_SETTINGS = ("runner", "wall time of this invocation [s]")

REBUILT_SETTING = "pages rebuilt from"
"""The setting a pages-only rebuild adds: which per-run CSV the page was rebuilt from, flying nothing."""


def shown_path(path: Path) -> str:
    """``path`` as a page names it: relative to the working directory when under it (the repository's root, for
    the committed pages), else as it is."""
    with contextlib.suppress(ValueError):
        return str(path.resolve().relative_to(Path.cwd().resolve()))
    return str(path)


def rebuilt_note(source: Path, runs: int) -> str:
    """The value of :data:`REBUILT_SETTING`."""
    return (f"{shown_path(source)} ({runs} runs), flying nothing; runner and wall time above are those of the "
            "invocation that flew or rescored the runs")


def flight_provenance(rows: Sequence[RunRow], invocation: Mapping[str, str]) -> Settings:
    """The last lines of 'What was flown': the runner and wall time of the invocation that flew the rows, the git
    revisions they were flown at, and (a rebuild) which CSV the page was rebuilt from."""
    return {
        **{key: invocation.get(key, "not recorded") for key in INVOCATION_SETTINGS},
        "flights flown at git revision(s)": ", ".join(sorted({str(r.get("git_revision", "unrecorded"))
                                                              for r in rows})),
        **({REBUILT_SETTING: invocation[REBUILT_SETTING]} if REBUILT_SETTING in invocation else {}),
    }


class RebuildSource(NamedTuple):
    """What a pages-only rebuild starts from: the per-run CSV, its rows (sorted by name) and the facts of the
    invocation that flew them (plus the rebuild note)."""

    csv: Path
    rows: list[RunRow]
    invocation: Invocation


def load_rebuild_source(what: str, source: Path, readme: Path | None, page: Path, say: Printer
                        ) -> RebuildSource | None:
    """For a --pages-only rebuild: the per-run CSV ``source``, its rows by name and the settings of the invocation
    that flew them from the ``summary.json`` beside it plus the rebuild note; None (said why) when the CSV is
    missing. The README block of ``page`` is checked first when ``readme`` is given (BlockError)."""
    if not source.is_file():
        say(f"{what}: --pages-only needs the per-run CSV {source}, which does not exist (fly the {what} first)")
        return None
    if readme is not None:
        check_block(readme, page.stem)
    rows = sorted(read_runs_csv(source), key=lambda r: r["name"])
    summary_path = source.parent / "summary.json"
    flown = json.loads(summary_path.read_text()).get("settings", {}) if summary_path.is_file() else {}
    invocation = {key: str(flown[key]) for key in INVOCATION_SETTINGS if key in flown}
    invocation[REBUILT_SETTING] = rebuilt_note(source, len(rows))
    return RebuildSource(source, rows, invocation)
