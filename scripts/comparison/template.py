"""The page template ``page.md``: named :class:`string.Template` blocks.

Each block starts with a line ``<!-- block: NAME -->`` and ends before the next one (see the
comment at the top of ``page.md``).
"""

from __future__ import annotations

from functools import cache
from pathlib import Path
from string import Template
from typing import Any

#: The template of the page.
TEMPLATE = Path(__file__).resolve().with_name("page.md")
_MARKER = "<!-- block: "


@cache
def blocks(path: Path = TEMPLATE) -> dict[str, Template]:
    """The named blocks of a page template (see the comment at the top of ``page.md``).

    Parameters
    ----------
    path : Path
        The template file.

    Returns
    -------
    dict of str to string.Template
    """
    out: dict[str, Template] = {}
    name: str | None = None
    lines: list[str] = []
    for line in path.read_text(encoding="utf-8").splitlines(keepends=True):
        if line.startswith(_MARKER) and line.rstrip().endswith("-->"):
            if name is not None:
                out[name] = Template("".join(lines).removesuffix("\n"))
            name, lines = line[len(_MARKER):].rstrip().removesuffix("-->").strip(), []
        else:
            lines.append(line)
    if name is not None:
        out[name] = Template("".join(lines).removesuffix("\n"))
    return out


def block(block_name: str, /, **values: Any) -> str:
    """A block of the template with ``values`` substituted (every placeholder needed).

    Parameters
    ----------
    block_name : str
        Block name.
    **values
        Placeholder values (formatted with ``str``).

    Returns
    -------
    str
    """
    return blocks()[block_name].substitute(values)

