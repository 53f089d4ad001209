"""MkDocs hook: the controller's mode policy as a table, generated when the site is built from
`tiltrack.control.modes.TRANSITIONS` (the table the compiled step reads) and its events' words,
so that the page a reader checks the policy against is the policy."""

from typing import Any

from tiltrack.control.modes import EVENTS, MODE_NAMES, TRANSITIONS

MARKER = "<!-- mode transitions -->"


def mode_table() -> str:
    """The transitions, one row each, in the order the step checks them.

    Returns
    -------
    str
        Markdown.
    """
    rows = ["| from | event | to |", "| --- | --- | --- |"]
    for row in TRANSITIONS:
        rows.append(f"| `{MODE_NAMES[row.source]}` | {EVENTS[row.event]} | "
                    f"`{MODE_NAMES[row.target]}` |")
    return "\n".join(rows)


def on_page_markdown(markdown: str, **_: Any) -> str:
    """MkDocs' hook: the marker becomes the table."""
    return markdown.replace(MARKER, mode_table()) if MARKER in markdown else markdown
