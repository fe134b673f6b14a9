"""The README's Python snippet runs, and docs/formats.md lists the columns the library uses.

The snippet is the per-frame API a perception engineer copies first, so a broken one fails
`make test`. The column lists in docs/formats.md are checked against the library's own
constants (trackfuse.channels, the tracks.csv writer), never against a copy of them.
"""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest

from trackfuse.channels import IMU_HEADER, OWNERS_HEADER, WIFI_HEADER
from trackfuse.io.datasets import TRACKS_CSV_HEADER

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
FORMATS = ROOT / "docs" / "formats.md"


def python_blocks(text: str) -> list[str]:
    """The bodies of the fenced ```python blocks of a Markdown text, in order."""
    return re.findall(r"^```python[ \t]*\n(.*?)^```[ \t]*$", text, flags=re.M | re.S)


def section(text: str, heading: str) -> str:
    """The text under `heading` (a whole Markdown heading line) up to the next heading of the
    same or a higher level."""
    level = len(heading) - len(heading.lstrip("#"))
    lines = text.splitlines()
    try:
        start = lines.index(heading)
    except ValueError:
        pytest.fail(f"{FORMATS.name}: no heading {heading!r}")
    body = []
    for line in lines[start + 1 :]:
        m = re.match(r"^(#+) ", line)
        if m and len(m.group(1)) <= level:
            break
        body.append(line)
    return "\n".join(body)


def table_names(text: str) -> list[str]:
    """Backticked names in the first cell of each Markdown table row, in order."""
    names: list[str] = []
    for line in text.splitlines():
        if line.startswith("| `"):
            names.extend(re.findall(r"`([^`]+)`", line.split("|")[1]))
    return names


def test_readme_python_snippet_runs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocks = python_blocks(README.read_text())
    assert blocks, "README.md has no ```python block"
    monkeypatch.chdir(tmp_path)  # whatever the snippet writes lands in a temporary folder
    namespace: dict[str, object] = {"__name__": "__readme__"}
    with contextlib.redirect_stdout(io.StringIO()):
        for i, code in enumerate(blocks, start=1):
            exec(compile(code, f"README.md python block {i}", "exec"), namespace)  # noqa: S102
    tracks = namespace.get("tracks")
    if tracks is not None:  # the per-frame snippet ends with tracker.finalize()
        import trackfuse as tf

        assert isinstance(tracks, list) and tracks, "the snippet's finalize() gave no tracks"
        assert all(isinstance(t, tf.Track) for t in tracks)


@pytest.mark.parametrize(
    ("heading", "header"),
    [
        ("### phones/imu.csv", IMU_HEADER),
        ("### phones/wifi.csv", WIFI_HEADER),
        ("### phones/owners.csv", OWNERS_HEADER),
        ("### tracks.csv", TRACKS_CSV_HEADER),
    ],
)
def test_formats_lists_the_library_columns(heading: str, header: tuple[str, ...]) -> None:
    assert FORMATS.is_file(), "docs/formats.md is missing"
    body = section(FORMATS.read_text(), heading)
    lines = [ln.strip() for ln in body.splitlines()]
    assert ",".join(header) in lines, f"{heading}: the header row {','.join(header)} is not listed"
    names = table_names(body)
    if names:  # a column table, where the section has one, names every column in file order
        assert tuple(names) == tuple(header), f"{heading}: the column table lists {names}"


def test_readme_phone_headers_match_the_library() -> None:
    """The quick start's header rows are the library's."""
    lines = [ln.strip() for ln in README.read_text().splitlines()]
    for header in (IMU_HEADER, WIFI_HEADER):
        assert ",".join(header) in lines
