"""One self-contained HTML page of a ``vtolpc verify`` or ``vtolpc compare`` output folder.

:func:`write_report` reads what the command left in its folder and writes a single file that opens
anywhere, offline: no script, no style sheet or image outside it (the PNG figures are embedded as
``data:image/png;base64`` URIs).

``verify`` folder (``manifest.json`` and ``summary.json``)
    The command that made it (rebuilt from the manifest), the summary (samples, fraction converged
    with its Wilson 95 % interval, settling-time quantiles, why samples failed: the ``reasons`` of
    ``summary.json``, and a suggested ``--t-final`` when every failure was still settling), the
    controllers side by side (``comparison.csv``, when several flew), the worst cases, every
    setting of the manifest and the figures (``*.png``).
``compare`` folder (``table.csv``)
    The command that made it (rebuilt from the controllers and scenarios of the table), the
    table (one row per controller x scenario), the notes of ``table.md`` and the overlay figures.

Anything else raises :class:`NotAnOutputFolder`, a ``ValueError`` with a one-line message.
"""

from __future__ import annotations

import base64
import csv
import html
import json
import math
import pathlib
import shlex
from collections.abc import Iterable, Mapping, Sequence

from vtolpc.verify.store import MANIFEST

__all__ = ["write_report", "report_html", "folder_kind", "NotAnOutputFolder"]

_SUMMARY = "summary.json"
_TABLE = "table.csv"

# The command-line option of each manifest setting that `vtolpc verify` takes as given.
_VERIFY_OPTIONS = (
    ("t_final", "--t-final"),
    ("dt", "--dt"),
    ("control", "--control"),
    ("control_rate", "--control-rate"),
    ("eps_x", "--eps-x"),
    ("eps_R_deg", "--eps-deg"),
    ("t_hold", "--t-hold"),
    ("chunk", "--chunk"),
    ("precision", "--precision"),
    ("attitude", "--attitude"),
    ("engine", "--engine"),
)
_SAMPLING_OPTIONS = (
    ("seed", "--seed"),
    ("radius", "--radius"),
    ("max_speed", "--max-speed"),
    ("max_rate", "--max-rate"),
    ("center", "--center"),
)
_WORST_COLUMNS = (
    "index",
    "label",
    "reason",
    "converged",
    "diverged",
    "diverge_time",
    "settle_time",
    "final_error",
    "final_attitude_error_deg",
    "max_tilt_deg",
)

_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.6em; } h2 { font-size: 1.2em; margin-top: 1.6em; border-bottom: 1px solid #ccc; }
table { border-collapse: collapse; margin: 0.5em 0; font-size: 0.9em; }
th, td { border: 1px solid #ccc; padding: 0.2em 0.6em; text-align: right; }
th { background: #f0f0f0; text-align: left; } td.text { text-align: left; }
div.wide { overflow-x: auto; }
pre { background: #f6f6f6; padding: 0.6em; white-space: pre-wrap; word-break: break-all; }
figure { margin: 1em 0; } img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85em; color: #555; }
"""


class NotAnOutputFolder(ValueError):
    """The folder given to :func:`write_report` holds neither a ``verify`` nor a ``compare`` output."""


def folder_kind(run_dir) -> str:
    """``"verify"`` or ``"compare"``: which command wrote ``run_dir``.

    Raises
    ------
    NotAnOutputFolder
        ``run_dir`` is not a folder, or holds neither ``manifest.json`` with ``summary.json``
        (verify) nor ``table.csv`` (compare).
    """
    d = pathlib.Path(run_dir)
    if not d.is_dir():
        raise NotAnOutputFolder(f"{d} is not a folder; give the output folder of `vtolpc verify` or `vtolpc compare`.")
    if (d / MANIFEST).is_file() and (d / _SUMMARY).is_file():
        return "verify"
    if (d / _TABLE).is_file():
        return "compare"
    raise NotAnOutputFolder(
        f"{d} is not the output of `vtolpc verify` (manifest.json and summary.json: a finished run) "
        f"or `vtolpc compare` (table.csv); give such a folder."
    )


def report_html(run_dir) -> str:
    """The HTML page of the ``verify`` or ``compare`` folder ``run_dir`` (module docstring)."""
    d = pathlib.Path(run_dir)
    kind = folder_kind(d)
    title, body = _verify_page(d) if kind == "verify" else _compare_page(d)
    return (
        '<!DOCTYPE html>\n<html lang="en">\n<head>\n<meta charset="utf-8">\n'
        f"<title>{_esc(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
        f"<h1>{_esc(title)}</h1>\n" + "\n".join(body) + _figures(d) + "\n</body>\n</html>\n"
    )


def write_report(run_dir, out=None) -> pathlib.Path:
    """Write :func:`report_html` of ``run_dir`` to ``out`` (default ``run_dir/report.html``); returns its path.

    Raises
    ------
    NotAnOutputFolder
        ``run_dir`` is not a verify or compare output folder, or one of its files does not parse.
    OSError
        ``out`` cannot be written.
    """
    d = pathlib.Path(run_dir)
    text = report_html(d)
    path = d / "report.html" if out is None else pathlib.Path(out)
    path.write_text(text, encoding="utf-8")
    return path


# ----------------------------------------------------------------------------- verify
def _verify_page(d: pathlib.Path) -> tuple[str, list[str]]:
    manifest, summary = _json(d / MANIFEST), _json(d / _SUMMARY)
    try:
        lo, hi = summary["ci95"]
        q = summary["settle_time_quantiles"]
        rows = [
            ("samples", summary["samples"]),
            ("converged", f"{summary['converged']} ({summary['fraction_converged']:.4f})"),
            ("95% Wilson interval", f"[{lo:.4f}, {hi:.4f}]"),
            ("diverged", summary["diverged"]),
            *((f"settling time {k}", _seconds(q.get(k))) for k in ("p50", "p90", "p99", "max")),
            *((f"reason: {r}", c) for r, c in summary.get("reasons", {}).items()),
        ]
    except (KeyError, TypeError, ValueError) as exc:
        raise NotAnOutputFolder(f"{d / _SUMMARY} is not a summary written by `vtolpc verify` (no {exc}).") from None
    if summary.get("suggested_t_final"):
        rows.append(("suggested --t-final", f"{summary['suggested_t_final']:g} s (every failure was still settling)"))
    if summary.get("engine_used"):
        rows.append(("engine", summary["engine_used"]))
    body = ["<h2>Command</h2>", f"<pre>{_esc(_verify_command(manifest))}</pre>", "<h2>Summary</h2>", _pairs(rows)]
    if (d / "comparison.csv").is_file():
        head, cells = _csv(d / "comparison.csv")
        body += ["<h2>Controllers side by side</h2>", _table(head, cells)]
    worst = summary.get("worst_cases", [])
    if worst:
        body += ["<h2>Worst cases</h2>", _table(_WORST_COLUMNS, [[c.get(k) for k in _WORST_COLUMNS] for c in worst])]
    body += ["<h2>Settings (manifest.json)</h2>", _pairs(sorted(manifest.items()))]
    return f"vtolpc verify: {manifest.get('scenario', d.name)}", body


def _verify_command(manifest: Mapping) -> str:
    """The ``vtolpc verify`` command line that writes a folder with this manifest."""
    words = ["vtolpc", "verify"]
    if "scenario" in manifest:
        words.append(str(manifest["scenario"]))
    sampling = manifest.get("sampling", {})
    if "initial_file" in sampling:
        words += ["--initial", str(sampling["initial_file"])]
    else:
        words += ["--samples", str(manifest.get("samples"))]
        words += _options(sampling, _SAMPLING_OPTIONS)
        if sampling.get("sobol"):
            words.append("--sobol")
    words += _options(manifest, _VERIFY_OPTIONS)
    for name in manifest.get("controllers", []):
        if len(manifest["controllers"]) > 1 or name != "scenario":
            words += ["--controller", name]
    return shlex.join(words)


def _options(settings: Mapping, options: Iterable[tuple[str, str]]) -> list[str]:
    out = []
    for key, option in options:
        v = settings.get(key)
        if v is not None:
            out += [option, f"{v:g}" if isinstance(v, float) else str(v)]
    return out


# ----------------------------------------------------------------------------- compare
def _compare_page(d: pathlib.Path) -> tuple[str, list[str]]:
    head, cells = _csv(d / _TABLE)
    if not {"controller", "scenario"} <= set(head):
        raise NotAnOutputFolder(
            f"{d / _TABLE} is not a table written by `vtolpc compare` (it needs the columns controller, scenario)."
        )
    controllers = list(dict.fromkeys(r[head.index("controller")] for r in cells))
    scenarios = list(dict.fromkeys(r[head.index("scenario")] for r in cells))
    words = [
        "vtolpc",
        "compare",
        *(w for c in controllers for w in ("-c", c)),
        *(w for s in scenarios for w in ("-s", s)),
        "--out",
        d.name,
    ]
    body = [
        "<h2>Command</h2>",
        f"<pre>{_esc(shlex.join(words))}</pre>",
        f"<p>{len(controllers)} controller(s) x {len(scenarios)} scenario(s); the table keeps every number at full precision. "
        "A compare folder records no other setting (--t-final, --dt, --control, --seed): the command shows what the table names.</p>",
        "<h2>Table (table.csv)</h2>",
        _table(head, cells),
    ]
    if (d / "table.md").is_file():
        notes = [
            line
            for line in (d / "table.md").read_text(encoding="utf-8").splitlines()
            if line and not line.startswith("|")
        ]
        if notes:
            body += ["<h2>Notes (table.md)</h2>", "\n".join(f"<p>{_esc(n)}</p>" for n in notes)]
    return f"vtolpc compare: {', '.join(scenarios)}", body


# ----------------------------------------------------------------------------- pieces
def _figures(d: pathlib.Path) -> str:
    """Every ``*.png`` of ``d`` and of its sub-folders (a controller's), embedded, in name order."""
    parts = []
    for png in sorted(d.rglob("*.png")):
        data = base64.b64encode(png.read_bytes()).decode("ascii")
        name = png.relative_to(d).as_posix()
        parts.append(
            f'<figure><img src="data:image/png;base64,{data}" alt="{_esc(name)}"><figcaption>{_esc(name)}</figcaption></figure>'
        )
    return "\n<h2>Figures</h2>\n" + "\n".join(parts) if parts else ""


def _json(path: pathlib.Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise NotAnOutputFolder(f"cannot read {path}: {exc}; run the command again to rewrite it.") from None
    if not isinstance(data, dict):
        raise NotAnOutputFolder(f"{path} is not a JSON object; run the command again to rewrite it.")
    return data


def _csv(path: pathlib.Path) -> tuple[list[str], list[list[str]]]:
    try:
        rows = list(csv.reader(path.read_text(encoding="utf-8").splitlines()))
    except (OSError, UnicodeDecodeError) as exc:
        raise NotAnOutputFolder(f"cannot read {path}: {exc}.") from None
    if not rows:
        raise NotAnOutputFolder(f"{path} is empty; run the command again to rewrite it.")
    return rows[0], [r for r in rows[1:] if r]


def _esc(v) -> str:
    return html.escape(str(v), quote=True)


def _cell(v) -> str:
    """A value as table text: ``-`` for None or an empty cell, floats to 6 significant digits."""
    if v is None or v == "":
        return "-"
    if isinstance(v, float):
        return f"{v:.6g}" if math.isfinite(v) else "-"
    if isinstance(v, (dict, list)):
        return json.dumps(v)
    if isinstance(v, str):
        try:
            f = float(v)
        except ValueError:
            return v
        return f"{f:.6g}" if "." in v or "e" in v.lower() else v
    return str(v)


def _is_text(v) -> bool:
    try:
        float(v)
    except (TypeError, ValueError):
        return True
    return isinstance(v, bool)


def _table(head: Sequence, rows: Iterable[Sequence]) -> str:
    lines = ['<div class="wide"><table>', "<tr>" + "".join(f"<th>{_esc(h)}</th>" for h in head) + "</tr>"]
    for row in rows:
        tds = "".join(
            f'<td class="text">{_esc(_cell(v))}</td>' if _is_text(v) else f"<td>{_esc(_cell(v))}</td>" for v in row
        )
        lines.append(f"<tr>{tds}</tr>")
    return "\n".join(lines + ["</table></div>"])


def _pairs(rows: Iterable[tuple]) -> str:
    """A two-column table: name, value."""
    lines = ["<table>"]
    for name, value in rows:
        lines.append(f'<tr><th>{_esc(name)}</th><td class="text">{_esc(_cell(value))}</td></tr>')
    return "\n".join(lines + ["</table>"])


def _seconds(v) -> str:
    return "-" if v is None else f"{v:.4g} s"
