"""The verdict's statistics on a diagnosis screen (:class:`warpdem.calib.screen.Screen`), with the
emulator's error in each candidate's sigma: the candidates ranked (:func:`rank_screen`), the
probability that more seeds flip a close decision (:func:`close_call`), more seeds where one is
close (:func:`settle`) and the residual patterns each candidate explains
(:func:`residual_patterns`). ``docs/diagnosis.md`` has the statistics."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from warpdem.calib.compare import residual_sigma
from warpdem.calib.diagnose import collinearity, rank_candidates, score_statistics
from warpdem.calib.screen import Screen

__all__ = ["Ranking", "rank_screen", "close_call", "settle", "residual_patterns"]


# --- the verdict's statistics with the emulator's error ------------------------------------------


@dataclass(frozen=True)
class Ranking:
    """The screen's candidates ranked: what :func:`rank_screen` and :func:`settle` return."""

    rows: list
    """The candidates' rows, best first (admissible first, then by score): those of
    :func:`~warpdem.calib.diagnose.rank_candidates` with the screen's q, _index (the candidate's
    column in the screen), emulator_error, u_emul, sensitivity_error and screen fields."""
    cos: np.ndarray
    """[K, K] |cos| between the candidates' projected columns at the common sigma, in the order of
    the screen's candidates (``_index``), not of ``rows``."""
    sigma0: np.ndarray
    """[C] the common residual sigma, sqrt(u_meas^2 + u_sim^2) (response units)."""
    sigmas: np.ndarray
    """[C, K] each candidate's sigma_k, with its emulator error (response units)."""
    added: list = field(default_factory=list)
    """What :func:`settle` added where a decision was close, a record per round and action
    (effects, action, seeds, new_runs, the flip probabilities; or skipped: "budget"); empty
    from :func:`rank_screen`."""


def rank_screen(scr: Screen, y, u_meas, names_free, iterations: int = 8) -> Ranking:
    """The candidates' rows (best first) of :func:`~warpdem.calib.diagnose.rank_candidates`,
    candidate k scored and refitted with sigma_k^2 = u_meas^2 + u_sim^2 + (phi_k e_k)^2; the |cos|
    matrix (at the common sigma); sigma0; sigma_k (:class:`Ranking`)."""
    sigma0 = residual_sigma(u_meas, scr.u_sim)
    K = len(scr.cands)
    sigmas = np.repeat(sigma0[:, None], K, axis=1)
    rows = []
    for k, c in enumerate(scr.cands):
        sig = sigma0
        for _ in range(iterations):
            J0 = scr.dEta0 / sig[:, None] if scr.dEta0 is not None else None
            row = rank_candidates(
                [c], (y - scr.eta0) / sig, J0, scr.dEtak[:, k : k + 1] / sig[:, None], sig, names_free
            )[0][0]
            phi = 1.0 if c.switch else row["fitted"]
            new = np.sqrt(sigma0**2 + (phi * scr.err[:, k]) ** 2)
            if not np.all(np.isfinite(new)) or np.max(np.abs(new - sig)) <= 1e-6 * np.max(sig):
                break
            sig = new
        sigmas[:, k] = sig
        u_emul = np.sqrt(np.maximum(sig**2 - sigma0**2, 0.0))
        row.update(
            q=float(min(1.0, row["p"] * K)),
            _index=k,
            emulator_error=float(np.max(u_emul)) if u_emul.size else 0.0,
            u_emul=u_emul.tolist(),
            sensitivity_error=scr.err[:, k].tolist(),
            **{
                "screen": scr.info[k].get("screen"),
                "screen_seeds": scr.info[k].get("seeds"),
                "screen_runs": scr.info[k].get("runs"),
            },
        )
        rows.append(row)
    J0 = scr.dEta0 / sigma0[:, None] if scr.dEta0 is not None else None
    cos = collinearity(score_statistics((y - scr.eta0) / sigma0, J0, scr.dEtak / sigma0[:, None])["J_tilde"])
    rows.sort(key=lambda row: (not row["admissible"], -row["score"]))
    return Ranking(rows, cos, sigma0, sigmas)


def close_call(scr: Screen, rows, sigmas, y, alpha: float, draws: int = 400, threshold: float = 0.05) -> dict:
    """Whether the best admissible candidate's significance (q < alpha), or, where it is
    significant, the order of the two best, could change once their sensitivities are known
    better: the share of draws of the columns, dEta_k + e_k z (z ~ N(0, 1) per condition, fixed
    seed), scored with the sigma that would remain without their finite-difference noise (the
    part seeds remove), in which it differs from now. Returns {p_order, p_verdict, close, refine
    (the emulated ones among the two)}."""
    top = [r for r in rows if r["admissible"]][:2]
    if not top:
        return {"p_order": 0.0, "p_verdict": 0.0, "close": False, "refine": []}
    K = len(scr.cands)
    rng = np.random.default_rng(0)
    sigma0 = np.sqrt(np.maximum(sigmas[:, top[0]["_index"]] ** 2 - np.asarray(top[0]["u_emul"]) ** 2, 0.0))
    lm = {}
    for r in top:
        k = r["_index"]
        phi = 1.0 if r["switch"] else r["fitted"]
        model = np.sqrt(np.maximum(scr.err[:, k] ** 2 - scr.noise[:, k] ** 2, 0.0))
        sig = np.sqrt(sigma0**2 + (phi * model) ** 2)
        sig = np.where(sig > 0, sig, 1.0)
        z = rng.standard_normal((len(y), draws))
        J = (scr.dEtak[:, k : k + 1] + scr.err[:, k : k + 1] * z) / sig[:, None]
        J0 = scr.dEta0 / sig[:, None] if scr.dEta0 is not None else None
        lm[k] = score_statistics((y - scr.eta0) / sig, J0, J)["lm"]
    a = top[0]["_index"]
    p_order = float(np.mean(lm[a] < lm[top[1]["_index"]])) if len(top) > 1 else 0.0
    sig_now = top[0]["q"] < alpha
    p_verdict = float(np.mean((np.minimum(1.0, stats.chi2.sf(lm[a], 1) * K) < alpha) != sig_now))
    # the order matters where the best one is (or may become) significant: it names the effect
    close = p_verdict > threshold or (sig_now and p_order > threshold)
    refine = [r["_index"] for r in top if scr.emulated[r["_index"]] and np.any(scr.err[:, r["_index"]] > 0)]
    return {
        "p_order": p_order,
        "p_verdict": p_verdict,
        "close": bool(close and refine),
        "refine": refine if close else [],
    }


def settle(
    scr: Screen, y, u_meas, names_free, alpha: float, *, max_extra_seeds: int = 3, afford=None, log=None
):
    """Spend runs where a decision is close (:func:`close_call`): a seed more for a close
    candidate whose sensitivity error is mostly finite-difference noise, its finite differences at
    every condition where the emulator's scale model dominates; re-rank; stop when the decision
    cannot change, after ``max_extra_seeds`` rounds, or when ``afford(batches)`` says no. Returns
    the last :class:`Ranking`, with ``added`` the record of what was added."""
    ranking = rank_screen(scr, y, u_meas, names_free)
    added = []
    for rnd in range(1, max_extra_seeds + 1):
        cc = close_call(scr, ranking.rows, ranking.sigmas, y, alpha)
        if not cc["close"]:
            break
        by_action: dict[str, list[int]] = {}
        for k in cc["refine"]:
            share = float(np.sum(scr.noise[:, k] ** 2) / max(np.sum(scr.err[:, k] ** 2), 1e-300))
            seed = share >= 0.5 and not scr.law[k]  # a moisture-read column has the spec's seeds already
            by_action.setdefault("seed" if seed else "full column", []).append(k)
        stop = False
        for action, ks in by_action.items():
            batches = scr.refine_batches(action, ks)
            if afford is not None and not afford(batches):
                added.append(
                    {
                        "round": rnd,
                        "effects": [scr.cands[k].effect for k in ks],
                        "action": action,
                        "skipped": "budget",
                    }
                )
                stop = True
                continue
            runs0 = len(scr.ev.records)
            (scr.add_seed if action == "seed" else scr.measure_full)(ks)
            added.append(
                {
                    "round": rnd,
                    "effects": [scr.cands[k].effect for k in ks],
                    "action": action,
                    "seeds": [scr.seeds[k] for k in ks],
                    "new_runs": len(scr.ev.records) - runs0,
                    "p_order_flip": cc["p_order"],
                    "p_verdict_flip": cc["p_verdict"],
                }
            )
            if log:
                names = ", ".join(scr.cands[k].effect for k in ks)
                flips = f"{cc['p_order']:.2f} / {cc['p_verdict']:.2f}"
                log(f"diagnose: close call (P flip {flips}): {action} for {names}")
        ranking = rank_screen(scr, y, u_meas, names_free)
        if stop:
            break
    return dataclasses.replace(ranking, added=added)


def residual_patterns(scr: Screen, rows, names_free) -> dict:
    """Per candidate, the linearised change of the simulated means it would bring with the free
    coefficients refitted beside it (the nested linear refit's phi and d_theta) [response units]:
    the pattern to hold against the residual."""
    by_effect = {row["effect"]: row for row in rows}
    out = {}
    for i, c in enumerate(scr.cands):
        row = by_effect[c.effect]
        change = scr.dEtak[:, i] * row["fitted"]
        if names_free:
            change = change + scr.dEta0 @ np.array([row["d_theta"][k] for k in names_free])
        out[c.effect] = change.tolist()
    return out
