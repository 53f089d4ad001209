"""MkDocs hook: the scenario key reference, generated when the site is built.

Every key of every section comes from the parameter dataclasses of `tiltrack.params`: its
default from the field, what it allows from the field's rule (the table the checks read), what
it means from the class's numpydoc ``Attributes``. A page that holds the marker gets the tables
in its place. A field that the docstring does not describe, or a docstring entry that names no
field, fails the build.
"""

import dataclasses
import inspect
import math
from typing import Any

import griffe

from tiltrack.params import OneOf, Range, Rule, rules_of
from tiltrack.scenario import DESIRED_DISTANCE, SECTIONS

MARKER = "<!-- scenario keys -->"

DESIRED_DISTANCE_MEANING = (
    "instead of d_x: the distance to keep [m]; d_x = f_x W / distance with the controller's "
    "nominal f_x and W, and `desired = [x_i, y_i]` for the rest (giving both it and a d_x is an "
    "error)")
"""The one key that is not a field (`tiltrack.scenario`), under [controller]."""


def _default_text(value: Any) -> str:
    if value is None:
        return "none"
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'`"{value}"`'
    if isinstance(value, tuple):
        return "[" + ", ".join(_default_text(v) for v in value) + "]"
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:g}" if isinstance(value, float) else str(value)


def _allowed_text(rule: Rule | None, default: Any) -> str:
    if rule is None:
        return "text"
    if isinstance(rule, OneOf):
        return "one of " + ", ".join(f"`{name}`" for name in rule.names())
    if isinstance(rule, Range) and isinstance(default, tuple):
        return f"{len(default)} numbers, each {rule.words()}"
    return rule.words()


def _one_or_each(names: list[str], texts: list[str], named: bool = False) -> str:
    """One text where all the keys share it, else each (named, or in the keys' order)."""
    if all(t == texts[0] for t in texts):
        return texts[0]
    if named:
        return "; ".join(f"`{n}`: {t}" for n, t in zip(names, texts, strict=True))
    return ", ".join(texts)


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _entries(cls: type) -> list[tuple[list[str], str]]:
    """(names, meaning) of each entry of the class's Attributes section."""
    doc = griffe.Docstring(inspect.getdoc(cls) or "", parser="numpy")
    out = []
    for section in doc.parse():
        if section.kind.value == "attributes":
            out += [([n.strip() for n in a.name.split(",")], a.description) for a in section.value]
    return out


def section_table(name: str, cls: type) -> str:
    """One section's table: key, default, what it allows, what it means.

    Parameters
    ----------
    name : str
        The section's name in a scenario file.
    cls : type
        Its dataclass.

    Returns
    -------
    str
        Markdown.
    """
    fields = {f.name: f for f in dataclasses.fields(cls)}
    rules = rules_of(cls)
    entries = _entries(cls)
    described = [n for names, _ in entries for n in names]
    unknown = sorted(set(described) - set(fields))
    missing = [n for n in fields if n not in described]
    if unknown or missing:
        raise ValueError(f"[{name}]: the docstring of {cls.__name__} describes {unknown} (no such "
                         f"key) and not {missing}")
    text = (inspect.getdoc(cls) or "").split("\nAttributes\n")[0]
    head = [_cell(paragraph) for paragraph in text.split("\n\n") if paragraph.strip()]
    rows = [f"### `[{name}]`", "", "\n\n".join(head), "", "| key | default | allowed | meaning |",
            "| --- | --- | --- | --- |"]
    for names, meaning in entries:
        defaults = [_default_text(fields[n].default) for n in names]
        allowed = [_allowed_text(rules.get(n), fields[n].default) for n in names]
        rows.append("| " + ", ".join(f"`{n}`" for n in names) + " | " + _one_or_each(names, defaults)
                    + " | " + _cell(_one_or_each(names, allowed, named=True)) + " | "
                    + _cell(meaning) + " |")
        if name == "controller" and "desired" in names:
            rows.append(f"| `desired_distance` | none | {DESIRED_DISTANCE.words()} | "
                        f"{_cell(DESIRED_DISTANCE_MEANING)} |")
    return "\n".join(rows)


def key_reference() -> str:
    """Every section's table, in the order of a scenario file (`tiltrack.scenario.SECTIONS`).

    Returns
    -------
    str
        Markdown.
    """
    return "\n\n".join(section_table(name, cls) for name, cls in SECTIONS.items())


def on_page_markdown(markdown: str, **_: Any) -> str:
    """MkDocs' hook: the marker becomes the reference."""
    return markdown.replace(MARKER, key_reference()) if MARKER in markdown else markdown
