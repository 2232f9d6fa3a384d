"""Helicopter identification: the differential-equation method against the integral operator,
over drawn wrong-parameter guesses (every p_i off by ±30 %, random signs) and three references
(set-point step, sine, travel ramp).

For each method and reference prints the median and worst elevation / travel error RMS (second
half of each run), how many runs diverged, and — the baseline measured in the same run — the
true-parameter RMS, with the ratio median / true.  Then the differential-equation method's
state-variable filter bandwidth ω_f swept on the sine from one guess (what the filter's noise
gain ω_f² costs).  The last line is JSON.

    python bench/heli_ident.py [--guesses 20] [--seconds 40] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import statistics
from concurrent.futures import ProcessPoolExecutor

from mechalab.services.heli.model import HeliPhysics, wrong_params
from mechalab.services.heli.study import REFERENCES, Outcome, run

METHODS = ("off", "de", "integral")


BANDWIDTHS = (3.0, 10.0, 20.0, 50.0, 120.0)  # [rad/s]


def one(job: tuple[str, int | None, str, float]) -> tuple[str, int | None, str, Outcome]:
    method, seed, ref, T = job
    guess = None if seed is None else wrong_params(HeliPhysics().params(), 0.3, seed=seed)
    return method, seed, ref, run(method, guess, ref, T)


def sweep(job: tuple[float, float]) -> tuple[float, Outcome]:
    w, T = job
    return w, run("de", wrong_params(HeliPhysics().params(), 0.3, seed=1), "sine", T, omega_f=w)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--guesses", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=40.0, help="simulated seconds per run")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    jobs = [("off", None, r, a.seconds) for r in REFERENCES]
    jobs += [(m, s, r, a.seconds) for m in METHODS for s in range(a.guesses) for r in REFERENCES]
    with ProcessPoolExecutor(a.workers) as ex:
        done = list(ex.map(one, jobs))
        swept = list(ex.map(sweep, [(w, a.seconds) for w in BANDWIDTHS]))
    true = {r: o for m, s, r, o in done if s is None}
    out: dict[str, object] = {"guesses": a.guesses, "seconds": a.seconds}
    print(f"{'reference':9} {'method':9} {'median e1/e2 mrad':>19} {'worst e1/e2 mrad':>19} "
          f"{'diverged':>8} {'true e1/e2':>12} {'ratio':>6}")
    for r in REFERENCES:
        t = true[r].rms
        for m in METHODS:
            os_ = [o for mm, s, rr, o in done if mm == m and rr == r and s is not None]
            e1 = [o.rms[0] * 1e3 for o in os_]
            e2 = [o.rms[1] * 1e3 for o in os_]
            med = (statistics.median(e1), statistics.median(e2))
            worst = (max(e1), max(e2))
            div = sum(o.diverged for o in os_)
            ratio = (med[0] ** 2 + med[1] ** 2) ** 0.5 / (1e3 * (t[0] ** 2 + t[1] ** 2) ** 0.5)
            print(f"{r:9} {m:9} {med[0]:9.1f}/{med[1]:9.1f} {worst[0]:9.1f}/{worst[1]:9.1f} {div:8d} "
                  f"{t[0] * 1e3:5.1f}/{t[1] * 1e3:5.1f} {ratio:6.1f}")
            out[f"{r}_{m}"] = {"median_mrad": [round(x, 2) for x in med], "worst_mrad": [round(x, 2) for x in worst],
                               "diverged": div, "ratio_to_true": round(ratio, 2)}
        out[f"{r}_true_mrad"] = [round(x * 1e3, 2) for x in t]
    print("differential-equation method, filter bandwidth ω_f (sine, guess 1): e1/e2 RMS mrad")
    for w, o in swept:
        flag = "  diverged" if o.diverged else ""
        print(f"  ω_f = {w:5.0f} rad/s: {o.rms[0] * 1e3:8.1f} / {o.rms[1] * 1e3:8.1f}{flag}")
    out["de_bandwidth_mrad"] = {f"{w:g}": [round(x * 1e3, 2) for x in o.rms] for w, o in swept}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
