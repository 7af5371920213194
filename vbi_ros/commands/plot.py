"""``vbi-ros plot BAG [--reference REF] -o OUT.png``: the paper's per-pass figures.

Panels (paper Figs. 4-6, 10, 11): S1/S2 overlay against odometer distance, S1 vs S2 scatter,
the subtraction D = S1 - S2 (Eq. 12), the spectrogram of D (segments of ``--segment-m``
metres, Fig. 10), and, with ``--reference``, the normalised cross-correlation of D with the
reference's D over the bridge and the matched reference (Fig. 11). Matplotlib Agg, no display.

The matched reference is drawn where the detector itself puts it (:func:`matched_reference`: the
entry event of ``vbi-ros detect`` with the same options, i.e. the GPS prior, the road
fingerprint and the wheelbase-lag correction included), not at the peak of a plain correlation of
D, which on a rough road can sit metres away (the correlation is still shown, for the figure).
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from vbi_ros.errors import UserError
from vbi_ros.outputs import atomic_output, check_output_path
from vbi_ros.vehicle_file import add_vehicle_argument, vehicle_settings

if TYPE_CHECKING:   # the detector is imported only when a reference is drawn
    from vbi_ros.detector.events import BridgeEvent


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", metavar="BAG", help="rosbag2 directory or .mcap file of one drive")
    p.add_argument("-o", "--output", required=True, help="output image (.png)")
    p.add_argument("--reference", default=None, metavar="REF",
                   help="reference signature (.npz): draw where the detector matched it, and the correlation")
    p.add_argument("--from-odom", type=float, default=None, metavar="M", help="first odometer metre shown")
    p.add_argument("--to-odom", type=float, default=None, metavar="M", help="last odometer metre shown")
    p.add_argument("--segment-m", type=float, default=1.0, help="spectrogram segment length (m)")
    add_vehicle_argument(p)


def matched_reference(bag, ref, cfg) -> tuple[float, BridgeEvent] | None:
    """``(shift_m, entry event)`` of the detector's own match of ``ref`` in ``bag``: live odometer
    minus reference odometer (the reference's entry lands on the event's ``odom_m``); None when
    the detector finds no entry of that bridge."""
    from vbi_ros.detector.offline import detect_bag

    for ev in detect_bag(bag, [ref], cfg):
        if ev.bridge_id == ref.bridge_id and ev.event == "entry":
            return ev.odom_m - ref.entry_m, ev
    return None


def run(args: argparse.Namespace) -> int:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy.signal import spectrogram

    from vbi_ros.detector.config import DetectorConfig
    from vbi_ros.detector.offline import gridded_pass
    from vbi_ros.detector.reference import load_reference

    if not (args.segment_m > 0):
        raise UserError("--segment-m must be > 0")
    check_output_path(args.output, "-o")  # before reading the bag
    cfg = DetectorConfig(**vehicle_settings(args))
    ref = load_reference(args.reference) if args.reference else None
    gp = gridded_pass(args.bag, cfg)
    g = gp.grid
    lo = g.x0_m if args.from_odom is None else args.from_odom
    hi = g.x_end_m if args.to_odom is None else args.to_odom
    w = g.slice_m(lo, hi)
    if len(w) < 16:
        raise UserError(f"nothing to plot between {lo} and {hi} m of odometer")
    x, s1, s2, d = w.x_m, w.front_mps2, w.rear_mps2, w.subtraction
    rows = 5 if ref is not None else 4
    fig, ax = plt.subplots(rows, 1, figsize=(10, 2.6 * rows), constrained_layout=True)
    ax[0].plot(x, s1, lw=0.6, label="S1 front")
    ax[0].plot(x, s2, lw=0.6, label="S2 rear (wheelbase-shifted)")
    ax[0].set(xlabel="odometer distance (m)", ylabel="acc (m/s²)", title=f"{args.bag}: spatially synchronised")
    ax[0].legend(loc="upper right", fontsize=8)
    ok = np.isfinite(s1) & np.isfinite(s2)
    ax[1].plot(s1[ok], s2[ok], ".", ms=1)
    ax[1].set(xlabel="S1 (m/s²)", ylabel="S2 (m/s²)", title="scatter (Fig. 5)")
    ax[2].plot(x, d, lw=0.6, color="k")
    ax[2].set(xlabel="odometer distance (m)", ylabel="D (m/s²)", title="subtraction S1 - S2 (Eq. 12)")
    nseg = max(8, int(round(args.segment_m / w.step_m)))
    dd = np.nan_to_num(d)
    if dd.size > nseg:
        f, xs, sxx = spectrogram(dd, fs=1.0 / w.step_m, nperseg=nseg, noverlap=nseg // 2)
        ax[3].pcolormesh(w.x0_m + xs, f, 10 * np.log10(sxx + 1e-20), shading="auto")
    ax[3].set(xlabel="odometer distance (m)", ylabel="cycles/m",
              title=f"spectrogram of D ({args.segment_m:g} m segments, Fig. 10)")
    match = None
    if ref is not None:
        match = matched_reference(args.bag, ref, cfg)
        _reference_panels(ax, w, dd, ref, match)
    try:
        with atomic_output(args.output, "wb", what="-o") as fh:
            fig.savefig(fh, dpi=110, format=Path(args.output).suffix.lstrip(".").lower() or "png")
    finally:
        plt.close(fig)
    if ref is not None:
        print(f"{ref.bridge_id}: " + (f"matched reference drawn with its entry at {match[1].odom_m:.2f} m of odometer "
                                      f"(the detector's entry event)" if match else "not detected, not drawn"),
              file=sys.stderr)
    print(f"wrote {args.output}", file=sys.stderr)
    return 0


def _reference_panels(ax, w, dd, ref, match) -> None:
    """Fig. 11: the plain NCC of D with the reference's D (for the figure) and the matched
    reference drawn at the detector's shift."""
    seg = ref.window.slice_m(ref.entry_m - 5.0, ref.exit_m + 5.0)
    r = seg.subtraction
    title = f"{ref.bridge_id}: not detected"
    if match is not None:
        shift, ev = match
        title = (f"{ref.bridge_id}: detector entry {ev.odom_m:.2f} m (score {ev.score:.2f}, {ev.method}), "
                 f"shift {shift:+.2f} m")
        ax[2].plot(seg.x_m + shift, r, lw=0.6, color="r", alpha=0.7, label="reference D, matched by the detector")
        ax[2].axvline(ev.odom_m, color="r", lw=0.8, ls="--")
        ax[2].legend(loc="upper right", fontsize=8)
    if dd.size > r.size:
        from scipy.signal import correlate
        rz = (r - r.mean()) / (np.linalg.norm(r - r.mean()) + 1e-30)
        num = correlate(dd, rz, mode="valid", method="fft")
        cs = np.concatenate(([0.0], np.cumsum(dd)))
        cs2 = np.concatenate(([0.0], np.cumsum(dd * dd)))
        n = r.size
        var = np.maximum((cs2[n:] - cs2[:-n]) - (cs[n:] - cs[:-n]) ** 2 / n, 1e-30)
        ncc = num / np.sqrt(var)
        shifts = w.x0_m + np.arange(ncc.size) * w.step_m - seg.x0_m
        ax[4].plot(shifts, ncc, lw=0.7, label="NCC of plain D (no GPS prior, no fingerprint)")
        if match is not None:
            ax[4].axvline(match[0], color="r", lw=0.8, label="detector's match")
        ax[4].legend(loc="upper right", fontsize=8)
        ax[4].set(xlabel="shift (m) = live odometer - reference odometer", ylabel="NCC", title=title)
    else:
        ax[4].set_title(title + " (window shorter than the reference signature)")
