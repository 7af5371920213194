"""Decision among the kink candidates found around the different coarse guesses."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from vbi_ros.alignment.kinks import min_sharpness
from vbi_ros.alignment.params import AlignParams
from vbi_ros.alignment.types import Alignment

__all__ = ["accepted", "pick_candidate"]


def _shift(f: dict, reference) -> float:
    return 0.5 * ((f["entry"].position_m - reference.entry_m) + (f["exit"].position_m - reference.exit_m))


def pick_candidate(cands: list, reference, fp_shift: float | None, env, p: AlignParams,
                   refused: Sequence = ()):
    """Choose among the kink candidates (:func:`_pick`), then weigh the kink pairs the activity
    check refused (``refused``: (source, fits)). That check is a screen, not a measurement: at a
    true exit the deck's last metres can move hardly more than the road beyond (ratio 1.3-1.4
    against 1.5 on the envelope suite, resurfaced seed 43), while a pair shifted a metre
    onto the deck passes it. So a refused pair more than ``tr_rival_m`` from the chosen kinks
    that they do not dominate (their weaker kink less than ``tr_dominance_ratio`` times as
    sharp as its weaker one, the rule between accepted rivals) leaves the kinks ambiguous; the
    bridge envelope (``env``, independent of the kinks, coarse) breaks the tie when it lies
    nearer the chosen pair, else there is no alignment, unless a fingerprint decides. (Envelope
    suite seeds 0-59: of the five passes with such a rival, the tie-break kept three correct
    ones and refused the wrong one and one correct pass at 17.7 m/s, whose envelope lay 2 m off.)
    Returns (fits or None, reason, summary)."""
    fits, why, summary = _pick(cands, reference, fp_shift, env, p)
    if fits is None or fp_shift is not None:
        return fits, why, summary
    mine, here = min_sharpness(fits), _shift(fits, reference)
    env_ok = math.isfinite(env.shift_m) and env.peak >= p.env_min_peak
    for source, other in refused:
        theirs, there = min_sharpness(other), _shift(other, reference)
        if not (abs(there - here) > p.tr_rival_m and theirs > 0.0 and mine < p.tr_dominance_ratio * theirs):
            continue
        if env_ok and abs(here - env.shift_m) < abs(there - env.shift_m):
            continue             # the bridge envelope, independent of the kinks, sides with the chosen pair
        return None, (f"kink pairs at contradicting shifts: a pair at {there:+.2f} m (around the {source} "
                      f"shift, sharpness {theirs:.3f}) failed only the activity check, the bridge envelope "
                      f"({env.shift_m:+.2f} m) is not nearer the chosen one ({summary})"), summary
    return fits, why, summary


def _pick(cands: list, reference, fp_shift: float | None, env, p: AlignParams):
    """Choose among the kink candidates accepted around the different guesses.

    A pair (both kinks, spaced by the span) outranks a single end (the other end assumed). A
    single end has no span to confirm it (any kink of du within the search range, e.g. the
    inversion error at a patch edge, would do): it is kept only when its shift is corroborated
    by an accepted fingerprint or a strong bridge envelope (``tr_single_min_env_peak``). Two
    candidates of the best rank at shifts more than ``tr_rival_m`` apart contradict each other:
    ``ok=False`` unless exactly one of them agrees with an accepted fingerprint (two independent
    measurements). A pair with an unresolved kink (weaker sharpness below ``tr_min_sharpness``)
    and no fingerprint is ambiguous when a resolved kink (``tr_resolved_sharpness``) of another
    candidate stands more than ``tr_rival_m`` from it: the span pairing finds such a pair
    anywhere, and the resolved kink says the bridge is elsewhere.
    Returns (fits or None, reason, summary)."""
    if not cands:
        return None, "", ""

    def shift(f):
        return _shift(f, reference)

    summary = ", ".join(f"{src}:{'single' if single else 'pair'}@{shift(f):+.2f}"
                        f"(sharpness {min_sharpness(f):.3f})" for src, f, single, _ in cands)
    pairs = [c for c in cands if not c[2]]
    if pairs:
        pool = pairs
    else:
        def corroborated(f):
            s_ = shift(f)
            if fp_shift is not None and abs(s_ - fp_shift) <= p.fp_transient_tol_m:
                return True
            return bool(env.peak >= p.tr_single_min_env_peak and math.isfinite(env.shift_m)
                        and abs(s_ - env.shift_m) <= p.tr_search_coarse_m)
        pool = [c for c in cands if corroborated(c[1])]
        if not pool:
            return None, (f"single kink not corroborated ({summary}; envelope peak {env.peak:.2f} "
                          f"< {p.tr_single_min_env_peak}, no fingerprint within {p.fp_transient_tol_m} m)"), summary
    first = pool[0][1]
    rivals = [c for c in pool if abs(shift(c[1]) - shift(first)) > p.tr_rival_m]
    if not rivals:
        # one cluster: the guesses agree on the bridge; the best-resolved fit gives the ends
        best = max(pool, key=lambda c: min_sharpness(c[1]))[1]
        if min_sharpness(best) < p.tr_min_sharpness and fp_shift is None:
            # an unresolved kink in the pair (the pairing with the span finds one anywhere)
            # against a resolved kink elsewhere (a single end, which ranks below): ambiguous
            far = [c for c in cands if min_sharpness(c[1]) >= p.tr_resolved_sharpness
                   and abs(shift(c[1]) - shift(best)) > p.tr_rival_m]
            if far:
                return None, f"an unresolved kink pair against resolved kinks elsewhere ({summary})", summary
        return best, "", summary
    if fp_shift is not None:
        agree = [c for c in pool if abs(shift(c[1]) - fp_shift) <= p.fp_transient_tol_m]
        if agree and all(abs(shift(c[1]) - shift(agree[0][1])) <= p.tr_rival_m for c in agree):
            return agree[0][1], "", summary
    # rivals: one cluster of resolved kinks (each end a clear minimum of its own residual)
    # against only barely resolved ones (an end forced by the pairing, hardly a minimum) decides
    clusters: list[list] = []
    for c in pool:
        for cl in clusters:
            if abs(shift(c[1]) - shift(cl[0][1])) <= p.tr_rival_m:
                cl.append(c)
                break
        else:
            clusters.append([c])
    sharp = [max(min_sharpness(c[1]) for c in cl) for cl in clusters]
    b = int(np.argmax(sharp))
    if sharp[b] >= p.tr_resolved_sharpness and all(
            v * p.tr_dominance_ratio <= sharp[b] for k, v in enumerate(sharp) if k != b):
        return max(clusters[b], key=lambda c: min_sharpness(c[1]))[1], "", summary
    kind = "kink pairs" if pairs else "single kinks"
    return None, f"{kind} at contradicting shifts ({summary})", summary


def accepted(reference, shift: float, entry: float, exit_: float, score: float, method: str,
            details: dict) -> Alignment:
    return Alignment(True, float(entry), float(exit_), float(shift), float(score), method, "", details)
