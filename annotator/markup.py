"""User strings in the UI's HTML and markdown, shown as literal text.

viser puts ``add_html`` content into the page as HTML and renders
``add_markdown`` content as MDX, which also runs ``{...}`` as JavaScript and
reads ``<Name ...>`` as components. Part, object, category and task names,
job errors and edit messages all come from users, so every one of them passes
through :func:`escape` before it is placed in either: each ASCII character
other than a letter, a digit or a space becomes a numeric character reference
(``<`` is ``&#60;``). HTML shows the reference as the character; in markdown
and MDX a character reference is literal text and never syntax, so one
function serves both. Plotly's text takes the same references.
"""

from __future__ import annotations

import string

MAX_SHOWN = 80
"""Characters of a user string shown in the UI by default; longer ones end with an ellipsis."""

_KEEP = set(string.ascii_letters + string.digits + " ")
_TABLE = {c: f"&#{c};" for c in range(0x21, 0x7F) if chr(c) not in _KEEP}
_TABLE.update({c: " " for c in (*range(0x20), 0x7F, 0x2028, 0x2029)})  # no line breaks


def escape(value: object, limit: int = MAX_SHOWN) -> str:
    """``str(value)`` as literal text for viser HTML or markdown, at most ``limit`` characters
    of it (control characters and line breaks become spaces)."""
    text = str(value)
    if len(text) > limit:
        text = text[:max(limit - 1, 0)] + "\u2026"
    return text.translate(_TABLE)
