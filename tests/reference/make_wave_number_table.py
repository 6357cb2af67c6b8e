"""Generate ``wave_numbers_mp.json``: high-precision wave numbers of the link with a
base spring ``K`` and a tip body ``(Lambda, Gamma, mu)``, computed with
:func:`mp_reference.mp_wave_numbers` (mpmath only, independent of ``flexctrl``).

Every parameter set is computed twice:

* the tabulated run, ``dps = 30`` with the default scan step 0.02, and
* a check run, ``dps = 40`` with a *different* scan step (0.013),

and the script fails unless both runs find the same number of roots and agree to
at least 27 significant digits on every root (so the 25 digits written are
correct, and no root was missed by one scan grid but not the other).

Usage::

    python tests/reference/make_wave_number_table.py [-j N] [-o OUT.json]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import sys
import time
from multiprocessing import Pool

import mpmath
from mpmath import mp

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mp_reference import SCAN_STEP, mp_determinant, mp_wave_numbers  # noqa: E402

DPS = 30
CHECK_DPS = 40
CHECK_STEP = 0.013
DIGITS = 25
MIN_AGREEMENT_DIGITS = 27
N_MODES = 50
N_MODES_INADMISSIBLE = 20

K_VALUES = [0, 1e-3, 1e-1, 1, 10, 1e2, 1e4, 1e6, 1e8, "inf"]
TIP_BODIES = [  # (Lambda, Gamma, mu)
    (0, 0, 0),
    (1, 0, 0),
    (0, 1, 0),
    (3.76, 0.96, 1.149),
    (100, 100, 0),
    (100, 0.5, 5),
    (0.7, 0.0028, 0.02),
    (2, 100, 10),
]
INADMISSIBLE_BODY = (3.76, 0.96, 3)  # seed paper's set: Lambda*Gamma < mu^2
INADMISSIBLE_K = [1, 100, 1e4]

OUT_DEFAULT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "wave_numbers_mp.json")


def _fmt(x):
    """Decimal string with DIGITS significant digits, fixed-point notation."""
    if x == 0:
        return "0"
    return mp.nstr(x, DIGITS, strip_zeros=False, min_fixed=-mp.inf, max_fixed=mp.inf)


def _cases():
    cases = []
    for body in TIP_BODIES:
        for K in K_VALUES:
            cases.append(dict(K=K, Lambda=body[0], Gamma=body[1], mu=body[2],
                              n_modes=N_MODES, admissible=True))
    for K in INADMISSIBLE_K:
        L, G, m = INADMISSIBLE_BODY
        cases.append(dict(K=K, Lambda=L, Gamma=G, mu=m,
                          n_modes=N_MODES_INADMISSIBLE, admissible=False))
    for i, c in enumerate(cases):
        c["id"] = i
    return cases


def _run_case(case):
    args = (case["K"], case["Lambda"], case["Gamma"], case["mu"], case["n_modes"])
    t0 = time.perf_counter()
    roots, info = mp_wave_numbers(*args, dps=DPS, return_info=True)
    t1 = time.perf_counter()
    check, cinfo = mp_wave_numbers(*args, dps=CHECK_DPS, scan_step=CHECK_STEP,
                                   return_info=True)
    t2 = time.perf_counter()
    if len(check) != len(roots):
        raise RuntimeError(f"case {case['id']}: root count differs between runs")
    with mp.workdps(CHECK_DPS + 10):
        worst = mp.inf
        for r, c in zip(roots, check):
            if c == 0:
                if r != 0:
                    raise RuntimeError(f"case {case['id']}: zero root mismatch")
                continue
            rel = abs(r - c) / abs(c)
            digits = -mp.log10(rel) if rel else mp.mpf(99)
            worst = min(worst, digits)
        with mp.workdps(DPS):
            max_det = max((abs(mp_determinant(r, case["K"], case["Lambda"],
                                              case["Gamma"], case["mu"]))
                           for r in roots if r != 0), default=mp.zero)
    if worst < MIN_AGREEMENT_DIGITS:
        raise RuntimeError(f"case {case['id']}: dps={DPS} and dps={CHECK_DPS} roots "
                           f"agree to only {mp.nstr(worst, 4)} digits")
    out = dict(case)
    out["wave_numbers"] = [_fmt(r) for r in roots]
    out["diagnostics"] = {
        "min_spacing": mp.nstr(info["min_spacing"], 6),
        "min_agreement_digits_vs_check_run": float(mp.nstr(min(worst, 99), 4)),
        "max_abs_scaled_det_at_roots": mp.nstr(max_det, 3),
        "local_min_rescans": info["n_local_min_rescans"],
        "local_min_rescans_check_run": cinfo["n_local_min_rescans"],
        "near_misses": [[mp.nstr(x, 10), mp.nstr(v, 3)] for x, v in
                        info["near_misses"] + cinfo["near_misses"]],
        "seconds": round(t1 - t0, 2),
        "seconds_check_run": round(t2 - t1, 2),
    }
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("-j", "--jobs", type=int, default=min(2, os.cpu_count() or 1))
    ap.add_argument("-o", "--output", default=OUT_DEFAULT)
    ns = ap.parse_args(argv)

    cases = _cases()
    t0 = time.perf_counter()
    if ns.jobs > 1:
        with Pool(ns.jobs) as pool:
            results = []
            for res in pool.imap(_run_case, cases):
                results.append(res)
                print(f"case {res['id']:3d} K={res['K']!s:>8} "
                      f"L,G,mu={res['Lambda']},{res['Gamma']},{res['mu']}: "
                      f"{res['diagnostics']['seconds']}+"
                      f"{res['diagnostics']['seconds_check_run']} s, "
                      f"min spacing {res['diagnostics']['min_spacing']}", flush=True)
    else:
        results = [_run_case(c) for c in cases]
    elapsed = time.perf_counter() - t0

    doc = {
        "description": "Wave numbers alpha_n of Phi'''' = alpha^4 Phi on [0,1] with "
                       "Phi(0)=0, Phi''(0)=K Phi'(0) (K='inf': Phi'(0)=0), "
                       "Phi''(1)=alpha^4 (Gamma Phi'(1) + mu Phi(1)), "
                       "Phi'''(1)=-alpha^4 (Lambda Phi(1) + mu Phi'(1)). "
                       "Ascending; the rigid-mode root 0 is listed first when K == 0.",
        "note": (
            "Generated by tests/reference/make_wave_number_table.py with "
            "tests/reference/mp_reference.py (mpmath only, independent of flexctrl). "
            "Roots are sign changes of the scaled 3x3 determinant det/cosh(alpha) in the "
            "basis (cos-cosh, sin, sinh), scanned in mpmath on a geometric grid "
            f"(ratio 1.02) for alpha<1 and a uniform grid of step {SCAN_STEP} above, with "
            "same-sign local minima of |det| re-scanned recursively, refined with "
            "mpmath.findroot (anderson) and verified as simple roots. The determinant is "
            "evaluated with ~0.434*alpha + 10 guard digits. Each set was recomputed at "
            f"dps={CHECK_DPS} with scan step {CHECK_STEP}; the two runs agree to at least "
            f"{MIN_AGREEMENT_DIGITS} significant digits on every root. Strings carry "
            f"{DIGITS} significant digits (fixed-point). Sets with admissible=false "
            "violate Lambda*Gamma >= mu^2 (indefinite tip inertia); only their real "
            "positive roots are listed. Float parameters are taken at their decimal "
            "value (3.76 means exactly 376/100, not the nearest binary double)."
        ),
        "dps": DPS,
        "check_dps": CHECK_DPS,
        "significant_digits": DIGITS,
        "scan_step": SCAN_STEP,
        "check_scan_step": CHECK_STEP,
        "generated": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "generation_seconds": round(elapsed, 1),
        "mpmath_version": mpmath.__version__,
        "python_version": platform.python_version(),
        "cases": results,
    }
    with open(ns.output, "w") as fh:
        json.dump(doc, fh, indent=1)
        fh.write("\n")
    print(f"wrote {ns.output}: {len(results)} cases in {elapsed:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
