"""The bootstrap section of ``vbi-ros report``: OUT/references/bootstrap.json as an HTML table.

Per inventory entry: status (confirmed / not confirmed / too few passes) and why, the ends in
the reference's metres with their uncertainty, their latitude/longitude with the GPS
uncertainty (and the note that a GPS bias common to all passes does not average out), passes
used / rejected, and for a refined reference whether its ends moved beyond their uncertainty.
"""
from __future__ import annotations

import html
import json
from pathlib import Path


def _f(x, nd: int = 3) -> str:
    return "–" if x is None else (f"{x:.{nd}f}" if isinstance(x, (int, float)) else html.escape(str(x)))


def load_bootstrap_report(out_dir) -> dict | None:
    """OUT/references/bootstrap.json (or OUT/bootstrap.json for a REFDIR); None if absent."""
    for p in (Path(out_dir) / "references" / "bootstrap.json", Path(out_dir) / "bootstrap.json"):
        if p.is_file():
            try:
                return json.loads(p.read_text(encoding="utf-8"))
            except (OSError, ValueError):
                return {"error": f"{p}: unreadable"}
    return None


def html_section(out_dir) -> str:
    """The section's HTML ('' when the run bootstrapped nothing)."""
    doc = load_bootstrap_report(out_dir)
    if doc is None:
        return ""
    if "error" in doc:
        return f"<h2>References bootstrapped from the inventory</h2><p>{html.escape(doc['error'])}</p>"
    s = doc.get("summary", {})
    rows = ["<h2>References bootstrapped from the inventory</h2>",
            (f"<p>{s.get('confirmed', 0)} of {s.get('bridges', 0)} inventory entries confirmed as bridges on the "
             f"driven road; {html.escape(str(doc.get('geo_note', '')))}.</p>"),
            ("<table><tr><th>bridge</th><th>status</th><th>passes used / rejected</th><th>entry (m) ± u</th>"
             "<th>exit (m) ± u</th><th>span (m)</th><th>entry lat, lon ± m</th><th>exit lat, lon ± m</th>"
             "<th>mode</th><th>moved</th><th>reason</th></tr>")]
    for b in doc.get("bridges", []):
        en, ex = b.get("entry") or {}, b.get("exit") or {}
        mv = b.get("refinement") or {}
        moved = "yes" if mv.get("moved_beyond_uncertainty") else ("no" if mv else "–")
        rows.append(
            f"<tr><td>{html.escape(b['bridge_id'])}</td><td>{html.escape(b.get('status', '?'))}</td>"
            f"<td>{b.get('n_used', 0)} / {len(b.get('rejected', []))}</td>"
            f"<td>{_f(en.get('odom_m'))} ± {_f(en.get('uncertainty_m'))}</td>"
            f"<td>{_f(ex.get('odom_m'))} ± {_f(ex.get('uncertainty_m'))}</td><td>{_f(b.get('span_m'))}</td>"
            f"<td>{_f(en.get('lat'), 7)}, {_f(en.get('lon'), 7)} ± {_f(en.get('geo_uncertainty_m'), 2)}</td>"
            f"<td>{_f(ex.get('lat'), 7)}, {_f(ex.get('lon'), 7)} ± {_f(ex.get('geo_uncertainty_m'), 2)}</td>"
            f"<td>{_f(b.get('mode'))}</td><td>{moved}</td><td style='text-align:left'>{html.escape(b.get('reason', ''))}</td></tr>")
    rows.append("</table>")
    return "\n".join(rows)
