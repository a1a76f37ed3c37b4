"""What the HTML reports share: the page skeleton, escaping, score levels, number formats.

Pages are self-contained files: inline CSS, PNG charts beside the page, no network. Every
piece of text that came from a person (student names, routine titles) goes through
:func:`esc`. A Content-Security-Policy allows only the page's own style and script (by
hash) and images from its folder, so even a slip in escaping could not run a script.

The one script marks, after the page has loaded, how many images really decoded
(``data-charts-loaded``) and how many there are (``data-charts-expected``); the browser
test reads both.
"""

from __future__ import annotations

import base64
import hashlib
import html
import math
from collections.abc import Iterable, Sequence
from datetime import datetime

from scoring.features import FEATURE_NAMES
from trainer.score_levels import LEVELS, UNKNOWN, level_of, shown_pct

# Level colours are the one scale's (trainer/score_levels.py), written into the CSS once.
_LEVEL_CSS = " ".join(
    f".{level.key} {{ color: {level.page_hex}; }}" for level in (*LEVELS, UNKNOWN)
)
UNKNOWN_COLOUR = UNKNOWN.page_hex

_CSS = """
body { font-family: "DejaVu Sans", Verdana, sans-serif; font-size: 20px; line-height: 1.45;
  color: #111; background: #fff; margin: 0; }
main { max-width: 1100px; margin: 0 auto; padding: 24px 28px 60px; }
h1 { font-size: 2.0em; margin: 0.2em 0 0.1em; }
h2 { font-size: 1.4em; margin: 1.6em 0 0.4em; border-bottom: 2px solid #ddd; }
h3 { font-size: 1.15em; margin: 1.2em 0 0.3em; }
p.sub { color: #333; margin-top: 0; }
p.note { color: #333; font-style: italic; }
.big { font-size: 2.6em; font-weight: bold; }
.level { font-weight: bold; }
LEVEL_CSS
.badge { display: inline-block; padding: 2px 10px; border-radius: 6px; font-weight: bold;
  border: 2px solid currentColor; }
table { border-collapse: collapse; margin: 0.5em 0 1em; }
th, td { border-bottom: 1px solid #ccc; padding: 6px 14px; text-align: left;
  vertical-align: top; }
th { background: #f1f3f4; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
img { max-width: 100%; height: auto; display: block; margin: 0.4em 0 1em; }
figure { margin: 0.6em 0 1.4em; }
.moments { display: flex; flex-wrap: wrap; gap: 12px 28px; }
.moments figure { margin: 0.4em 0; max-width: 470px; }
.moments img { margin: 0 0 0.3em; }
figcaption { color: #333; }
footer { margin-top: 3em; color: #444; font-size: 0.85em; }
""".replace("LEVEL_CSS", _LEVEL_CSS)

_SCRIPT = """
window.addEventListener("load", function () {
  var images = document.images, loaded = 0;
  for (var i = 0; i < images.length; i++) {
    if (images[i].complete && images[i].naturalWidth > 0) { loaded += 1; }
  }
  document.body.dataset.chartsLoaded = String(loaded);
  document.body.dataset.chartsExpected = String(images.length);
});
"""


def _csp_hash(text: str) -> str:
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return "'sha256-" + base64.b64encode(digest).decode("ascii") + "'"


CONTENT_SECURITY_POLICY = (
    f"default-src 'none'; img-src 'self'; style-src {_csp_hash(_CSS)}; "
    f"script-src {_csp_hash(_SCRIPT)}; base-uri 'none'; form-action 'none'"
)


def esc(value: object) -> str:
    """Text made safe for HTML content and attribute values."""
    return html.escape(str(value), quote=True)


def page(title: str, body: Iterable[str], footer: str = "") -> str:
    """A whole page: ``title`` is plain text (escaped here); ``body`` parts are HTML."""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        '<meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f'<meta http-equiv="Content-Security-Policy" content="{CONTENT_SECURITY_POLICY}">\n'
        '<meta name="referrer" content="no-referrer">\n'
        f"<title>{esc(title)}</title>\n<style>{_CSS}</style>\n</head>\n<body>\n<main>\n"
        + "\n".join(body)
        + (f"\n<footer>{footer}</footer>" if footer else "")
        + f"\n</main>\n<script>{_SCRIPT}</script>\n</body>\n</html>\n"
    )


# ----------------------------------------------------------------------------- pieces


def level_colour(pct: float | None) -> str:
    """A score's level colour on a white page."""
    return level_of(pct).page_hex


def pct_text(pct: float | None) -> str:
    return "not measured" if pct is None or not math.isfinite(pct) else shown_pct(pct)


def pct_html(pct: float | None) -> str:
    """A score with its level word, coloured (the word carries it without colour too)."""
    level = level_of(pct)
    if level is UNKNOWN:
        return '<span class="unknown">not measured</span>'
    return (
        f'<span class="{level.key}">{shown_pct(pct)} '
        f'<span class="level">({esc(level.word)})</span></span>'
    )


def change_text(change: float | None) -> str:
    if change is None or not math.isfinite(change):
        return "-"
    if abs(change) < 0.05:
        return "no change"
    return f"{change:+.1f} points"


def limb_label(limb: str) -> str:
    return limb.replace("_", " ")


def lag_text(lag_ms: float | None) -> str:
    if lag_ms is None or not math.isfinite(lag_ms):
        return "not measured"
    if abs(lag_ms) < 0.5:
        return "on the beat"
    return f"{abs(lag_ms):.0f} ms {'late' if lag_ms > 0 else 'early'}"


def when_text(moment: datetime) -> str:
    return moment.strftime("%Y-%m-%d %H:%M UTC")


def table(
    headers: Sequence[str], rows: Iterable[Sequence[str]], numeric: set[int] | None = None
) -> str:
    """A table: ``headers`` are plain text, cells are HTML; ``numeric`` columns right-aligned."""
    numeric = numeric or set()
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    lines = [f"<table>\n<tr>{head}</tr>" if any(headers) else "<table>"]
    for row in rows:
        cells = "".join(
            f'<td class="num">{c}</td>' if i in numeric else f"<td>{c}</td>"
            for i, c in enumerate(row)
        )
        lines.append(f"<tr>{cells}</tr>")
    lines.append("</table>")
    return "\n".join(lines)


def figure(file_name: str, alt: str, caption: str = "") -> str:
    """An image beside the page (``file_name`` is ours: a plain name), with alt text."""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{esc(file_name)}" alt="{esc(alt)}">{cap}</figure>'


def note(text: str) -> str:
    return f'<p class="note">{esc(text)}</p>'


def limb_order() -> tuple[str, ...]:
    return FEATURE_NAMES
