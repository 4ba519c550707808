"""The pieces every report page is made of: its style, embedded PNG images and figures, a
method's colour, a metric's heading, tables that scroll."""

from __future__ import annotations

import base64
import html
import io as stdio

from . import metric_table


def png(fig) -> str:
    buffer = stdio.BytesIO()
    fig.savefig(buffer, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    return base64.b64encode(buffer.getvalue()).decode("ascii")


def img(data: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{data}">'


def figure(img: str, caption: str) -> str:
    return f"<figure>{img}<figcaption>{caption}</figcaption></figure>"


def colour(method: str) -> str:
    """A method's colour in every report: the sampler registry's (:func:`pipeline.samplers.base.colour_of`)."""
    from pipeline.samplers import methods
    from pipeline.samplers.base import colour_of

    methods()  # plug-ins registered, so their own colours are known
    return colour_of(method)


def heading(m: metric_table.Metric) -> str:
    """A metric's column or axis label with its unit: "RMSE (radiance)", "sampling time (s)"."""
    return m.label if not m.unit or m.label.endswith(f"({m.unit})") else f"{m.label} ({m.unit})"


def scroll(table: str) -> str:
    """A table in a box that scrolls sideways when it is wider than the page."""
    return f'<div class="scroll">{table}</div>'


#: The pages' style: at most 1100 px of text, tables scrolling inside their box when wider.
STYLE = (
    "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}"
    ".scroll{overflow-x:auto;max-width:100%}"
    "table{border-collapse:collapse;margin:0.5em 0}td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}"
    "caption{text-align:left;color:#555;font-size:90%;padding:2px 0}"
    "td.best{font-weight:bold;background:#e6f4e6}td.second{font-style:italic;background:#f4f4e0}"
    "img{max-width:100%;display:block;margin:0.5em 0}figure{margin:1em 0}"
    "figcaption{color:#555;font-size:90%}.note{color:#666;font-size:90%}"
    ".verdict{font-size:130%;font-weight:bold;background:#eef4ff;border-left:6px solid #36c;padding:0.5em}"
    "nav#toc{background:#f6f6f6;padding:0.3em 1em;display:inline-block}nav#toc ol{margin:0.3em 0}"
)
