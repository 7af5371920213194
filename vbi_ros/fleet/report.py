"""Per-bridge HTML report of a fleet output directory (matplotlib Agg, PNGs embedded as base64).

For each bridge: a table of the consensus; the per-pass end positions as offsets from the
consensus (map-free, metres along the road) against pass time -- from each pass's GPS
(``along_m``) and, for simulated bags, from the true chainage at the event stamp; and the
bridge indicator over time (per-pass first-frequency peaks, the combined estimate per time bin
and overall, the on-bridge band energy of D), plus the fleet-combined spectrum.
"""
from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
from pathlib import Path

import numpy as np

from vbi_ros.errors import UserError
from vbi_ros.fleet.ledger import atomic_write_bytes


def _png(fig) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _dates(stamps_ns) -> list:
    return [_dt.datetime.fromtimestamp(int(s) / 1e9, tz=_dt.timezone.utc) for s in stamps_ns]


def _time_axis(ax) -> None:
    """Dates with the year and the time zone (UTC) on a time axis."""
    import matplotlib.dates as mdates
    ax.xaxis.set_major_formatter(mdates.DateFormatter("%Y-%m-%d %H:%M", tz=_dt.timezone.utc))
    ax.set_xlabel("time (UTC)")
    ax.tick_params(axis="x", labelrotation=30, labelsize=8)


def detector_error(end: dict) -> tuple[str, float | None]:
    """The detector's own error statistic of one bridge end, as (what, metres): the spread (MAD)
    of the true chainage at the event stamps when the bags carry ground truth (simulation), else
    None. Never the GPS spread, which measures the receivers, not the detector."""
    mad = (end.get("truth_chainage_m") or {}).get("mad")
    return ("MAD of the true chainage at the events", mad) if mad is not None else ("no ground truth", None)


def bridge_figures(b: dict) -> list[tuple[str, str]]:
    """(title, base64 PNG) figures for one bridge summary of bridges.json."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figs: list[tuple[str, str]] = []
    passes = sorted(b.get("passes", []), key=lambda p: p["stamp_ns"])
    if passes:
        fig, axes = plt.subplots(1, 2, figsize=(11, 3.6), gridspec_kw={"wspace": 0.45})
        have_truth = any(p.get("entry_truth_chainage_m") is not None for p in passes)
        panels = [("along_m", "from each pass's GPS (m)")]
        if have_truth:
            panels.append(("truth_chainage_m", "true chainage at the event (m, simulation)"))
        for ax, (key, label) in zip(axes, panels):
            for end, marker in (("entry", "o"), ("exit", "x")):
                cons = b.get(end, {}).get(key, {}).get("median")
                pts = [(p["stamp_ns"], p.get(f"{end}_{key}")) for p in passes if p.get(f"{end}_{key}") is not None]
                if cons is None or not pts:
                    continue
                ax.plot(_dates([t for t, _ in pts]), [v - cons for _, v in pts], marker, ls="", ms=7, mfc="none",
                        label=f"{end} (MAD {b[end][key]['mad']:.3f} m)")
            ax.axhline(0.0, color="k", lw=0.8)
            ax.set_ylabel(f"offset from consensus\n{label}")
            ax.legend(fontsize=8)
            _time_axis(ax)
        if len(panels) == 1:
            axes[1].set_visible(False)
        fig.suptitle(f"{b['bridge_id']}: end positions per pass ({b['n_passes']} passes)")
        figs.append(("positions", _png(fig)))
        plt.close(fig)

    ind = b.get("indicator", {})
    fpass = [(p["stamp_ns"], p["peak_frequency_hz"], p.get("band_energy")) for p in passes
             if p.get("peak_frequency_hz") is not None]
    if fpass:
        fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(14, 3.6), gridspec_kw={"wspace": 0.45})
        ax1.plot(_dates([t for t, _, _ in fpass]), [f for _, f, _ in fpass], "o", ms=4, label="per pass")
        bins = [x for x in ind.get("bins", []) if x.get("frequency_hz") is not None]
        if bins:
            ax1.plot(_dates([x["start_unix_s"] * 1e9 for x in bins]), [x["frequency_hz"] for x in bins], "-",
                     label="combined per day")
        if ind.get("frequency_hz") is not None:
            ax1.axhline(ind["frequency_hz"], color="k", ls="--", lw=0.8,
                        label=f"fleet {ind['frequency_hz']:.3f} Hz")
        trend, se = ind.get("trend_hz_per_day"), ind.get("trend_se_hz_per_day")
        if trend is not None:
            ax1.set_title(f"trend {trend:+.4f} ± {se:.4f} Hz/day (slope ± 1 s.e.)" if se is not None
                          else f"trend {trend:+.4f} Hz/day", fontsize=9)
        ax1.set_ylabel("first bridge frequency (Hz)")
        ax1.legend(fontsize=8)
        _time_axis(ax1)
        ax2.plot(_dates([t for t, _, _ in fpass]), [e for _, _, e in fpass], "o", ms=4)
        ax2.set_ylabel("band energy of D on the bridge\n((m/s²)² s)")
        _time_axis(ax2)
        spec = ind.get("spectrum")
        if spec:
            dens = np.asarray(spec["density"])
            f = spec["f0_hz"] + spec["df_hz"] * np.arange(len(dens))
            ax3.plot(f, dens)
            if ind.get("frequency_hz") is not None:
                ax3.axvline(ind["frequency_hz"], color="k", ls="--", lw=0.8)
            ax3.set_xlabel("frequency (Hz)")
            ax3.set_ylabel("mean normalised spectrum of D")
        fig.suptitle(f"{b['bridge_id']}: bridge indicator")
        figs.append(("indicator", _png(fig)))
        plt.close(fig)
    return figs


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return html.escape(str(x))


def write_report(out_dir: str | Path, path: str | Path | None = None) -> Path:
    """Write ``OUT/report.html`` (or ``path``) from ``OUT/bridges.json``; returns the path."""
    out = Path(out_dir)
    src = out / "bridges.json"
    try:
        doc = json.loads(src.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise UserError(f"{src}: not found (run `vbi-ros fleet ... -o {out}` first)") from None
    except (OSError, ValueError) as exc:
        raise UserError(f"{src}: unreadable ({exc})") from None
    bridges = doc.get("bridges")
    if not isinstance(bridges, list):
        raise UserError(f"{src}: no 'bridges' list")
    summary = {}
    if (out / "summary.json").is_file():
        summary = json.loads((out / "summary.json").read_text(encoding="utf-8"))
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>vbi_ros fleet report</title>",
             "<style>body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
             "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}</style>"
             "</head><body>",
             f"<h1>Bridge fleet report</h1><p>{html.escape(str(out))}: {summary.get('n_bags_done', '?')} bags, "
             f"{summary.get('n_events', '?')} events, {summary.get('n_failed', 0)} failed bags, "
             f"{len(bridges)} bridges.</p>",
             "<p>Detector error: the spread (MAD) of the true chainage at the event stamps over passes "
             "(simulated bags with ground truth); the GPS spread of the event positions measures the "
             "receivers, not the detector, and is listed last. Trend: least-squares slope of the per-pass "
             "first frequency against time ± its standard error. Times are UTC.</p>",
             "<table><tr><th>bridge</th><th>passes</th><th>vehicles</th>"
             "<th>entry detector error MAD (m)</th><th>exit detector error MAD (m)</th>"
             "<th>span by odometer, median ± MAD (m)</th><th>entry lat, lon</th><th>exit lat, lon</th>"
             "<th>f₁ fleet (Hz)</th><th>f₁ per-pass MAD (Hz)</th><th>trend ± s.e. (Hz/day)</th>"
             "<th>entry / exit GPS spread MAD (m)</th></tr>"]
    for b in bridges:
        en, ex, ind = b.get("entry", {}), b.get("exit", {}), b.get("indicator", {})
        span = b.get("span_odom_m") or {}
        trend, se = ind.get("trend_hz_per_day"), ind.get("trend_se_hz_per_day")
        parts.append(
            f"<tr><td>{html.escape(b['bridge_id'])}</td><td>{b['n_passes']}</td><td>{len(b.get('vehicles', []))}</td>"
            f"<td>{_fmt(detector_error(en)[1])}</td><td>{_fmt(detector_error(ex)[1])}</td>"
            f"<td>{_fmt(span.get('median'))} ± {_fmt(span.get('mad'))}</td>"
            f"<td>{_fmt(en.get('latitude'), 7)}, {_fmt(en.get('longitude'), 7)}</td>"
            f"<td>{_fmt(ex.get('latitude'), 7)}, {_fmt(ex.get('longitude'), 7)}</td>"
            f"<td>{_fmt(ind.get('frequency_hz'))}</td>"
            f"<td>{_fmt(ind.get('per_pass_frequency_hz', {}).get('mad'))}</td>"
            f"<td>{_fmt(trend, 4)} ± {_fmt(se, 4)}</td>"
            f"<td>{_fmt(en.get('along_m', {}).get('mad'))} / {_fmt(ex.get('along_m', {}).get('mad'))}</td></tr>")
    parts.append("</table>")
    for b in bridges:
        parts.append(f"<h2>{html.escape(b['bridge_id'])}</h2>")
        for title, png in bridge_figures(b):
            parts.append(f"<p><img alt='{html.escape(b['bridge_id'])} {title}' src='data:image/png;base64,{png}'></p>")
    from vbi_ros.bootstrap.report import html_section  # the bootstrap's own section (issue 13)
    parts.append(html_section(out))
    parts.append("</body></html>")
    dest = Path(path) if path else out / "report.html"
    atomic_write_bytes(dest, "\n".join(parts).encode("utf-8"))
    return dest
