"""The diagnosis screen: the sensitivity d eta / d phi_k of every candidate effect at every measured
condition, from shared runs and an emulator instead of one finite difference per candidate x
condition x seed (``docs/diagnosis.md``).

``screen="full"``: every candidate's finite difference at every condition with the spec's seeds
(1 + p + K points x conditions x seeds).

``screen="shared"`` (default): the baseline and the free coefficients' differences are simulated at
every condition (the residual and J0 need them). A candidate whose parameter does not depend on
the condition (its form and fixed parameters name no condition column, and its effect is not a
property law that reads the moisture itself) gets its finite difference at one condition of each
group (test, response and the values of the *setup* columns, e.g. a throw's measuring point: the
condition columns no expression of the spec or of a candidate reads), the group's middle one in
the *state* columns (those the expressions read: the moisture), with one seed, the baseline's
first (common random numbers). Its sensitivity at the group's other conditions is emulated: the
measured one scaled by s(c) = the median over the resolved free coefficients i of
dEta0_i(c) / dEta0_i(mid). The emulator's error of the sensitivity,

    e_k(c)^2 = (noise_k |s(c)|)^2 + (|dEta_k(mid)| spread(c))^2,

has the finite-difference noise (the seeds' scatter of the paired differences when a candidate has
two seeds or more, else sqrt(2) sd_run / step) and the scale model's own uncertainty (the largest
deviation of the free coefficients' ratios from s(c); with one resolved coefficient |s(c) - 1|,
the difference from a constant sensitivity). At the fitted phi_k it is u_emul,k(c) = |phi_k|
e_k(c), and candidate k's score and linearised refit weigh the residuals by
sigma_k^2 = u_meas^2 + u_sim^2 + u_emul,k^2 (phi_k and sigma_k solved together by a few fixed-point
steps). The errors are treated as independent between conditions (an emulated column's noise is in
truth common to its group: a pure rescaling of a column, which the fitted phi absorbs).

A candidate that reads the moisture alone (:func:`moisture_law`: a form naming ``moisture``, or a
property law that is not condition-free) is simulated at three conditions of each moisture group
(test, response and the other condition columns): the driest, the middle and the wettest
moisture, with the spec's seeds (or ``cand_seeds``). Between them its sensitivity is the
piecewise-linear interpolation (weights w_j), with the error

    e_k(c)^2 = sum_j (w_j noise_j)^2 + (|delta| g(t))^2,

delta the middle node's deviation from the chord between the extremes, g(t) the gap between the
quadratic through the three nodes and the interpolation at the condition's place t in the range.
It enters sigma_k as the condition-free emulator's error does. A candidate that reads another
condition column is simulated at every condition. :func:`~warpdem.calib.screen_rank.settle` then
spends seeds where a decision is close (the verdict's statistics: :mod:`warpdem.calib.screen_rank`).
"""

from __future__ import annotations

import math

import numpy as np

from warpdem.calib.spec import Expression, Point

__all__ = [
    "SCREENS",
    "Screen",
    "condition_free",
    "moisture_law",
    "state_columns",
]

SCREENS = ("shared", "full")


def state_columns(spec, cands, cond_cols) -> set[str]:
    """The condition columns an expression of the spec or of a candidate reads, and the moisture
    (the property laws read it themselves)."""
    names: set[str] = set()
    exprs = list(spec.parameters.values())
    exprs += [e for t in spec.tests.values() for e in t.parameters.values()]
    exprs += [e for eff in spec.effects for e in eff.params.values()]
    for c in cands:
        exprs += list(c.effect_spec().params.values())
    for e in exprs:
        names |= set(e.names)
    return {c for c in cond_cols if c in names or c == "moisture"}


def condition_free(c, cond_cols) -> bool:
    """Whether candidate ``c``'s parameters do not depend on the conditions: its form and fixed
    parameters name no condition column and its effect is not a property law that reads the
    conditions (a catalogue property law tagged "moisture", or one without tags: a user's).
    ``[candidates.NAME] condition_free = true / false`` decides instead when given."""
    if c.condition_free is not None:
        return bool(c.condition_free)
    from warpdem import effects as registry

    used = set(Expression(c.form.replace("phi", "phi_"), c.effect).names)
    for v in c.fixed.values():
        used |= set(Expression(v, c.effect).names)
    if used & set(cond_cols):
        return False
    eff = registry.get(c.effect)
    return not (eff.kind == "property" and ("moisture" in eff.tags or not eff.tags))


def moisture_law(c, cond_cols) -> bool:
    """Whether candidate ``c`` reads the conditions through the moisture alone (a form or fixed
    parameter naming ``moisture`` and no other condition column, or a property law), so that its
    sensitivity can be emulated along the moisture from three of its conditions per group."""
    if "moisture" not in cond_cols:
        return False
    used = set(Expression(c.form.replace("phi", "phi_"), c.effect).names)
    for v in c.fixed.values():
        used |= set(Expression(v, c.effect).names)
    if used & (set(cond_cols) - {"moisture"}):
        return False
    from warpdem import effects as registry

    return "moisture" in used or registry.get(c.effect).kind == "property"


def _stats(values):
    n = np.sum(np.isfinite(values), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(n > 0, np.nansum(values, axis=-1) / np.maximum(n, 1), np.nan)
        dev = np.where(np.isfinite(values), values - mean[..., None], 0.0)
        sd = np.where(n > 1, np.sqrt(np.sum(dev**2, axis=-1) / np.maximum(n - 1, 1)), np.nan)
    return mean, sd, n


class Screen:
    """The sensitivities of the candidates ``cands`` at ``theta`` (free-coefficient steps ``h``),
    simulated with evaluator ``ev``. After :meth:`run`: ``eta0``, ``u_sim`` [C], ``dEta0`` [C, p],
    ``dEtak``, ``err``, ``noise`` [C, K] (response units per unit phi) and ``info`` per candidate."""

    def __init__(self, ev, spec, cands, theta, h, mode: str = "shared", cand_seeds: int | None = None):
        from warpdem.errors import InputError

        if mode not in SCREENS:
            raise InputError(f"screen = {mode!r} is not allowed: expected one of {SCREENS}")
        self.ev, self.spec, self.cands, self.theta, self.h, self.mode = ev, spec, cands, theta, h, mode
        s = ev.summary
        cols = list(ev.condition_columns)
        state = state_columns(spec, cands, cols)
        setup = [c for c in cols if c not in state]
        key = np.array(
            [
                "/".join(map(str, [row["test"], row["response"]] + [row[c] for c in setup]))
                for _, row in s.iterrows()
            ]
        )
        C = len(s)
        self.mid_of = np.arange(C)
        st = sorted(state)
        for g in dict.fromkeys(key):
            sel = np.flatnonzero(key == g)
            X = s.loc[sel, st].to_numpy(float) if st else np.zeros((len(sel), 0))
            lo, hi = np.nanmin(X, axis=0) if st else 0, np.nanmax(X, axis=0) if st else 0
            z = np.where(hi > lo, (X - lo) / np.where(hi > lo, hi - lo, 1.0), 0.5) if st else X
            self.mid_of[sel] = sel[int(np.argmin(np.nansum((z - 0.5) ** 2, axis=1)))] if st else sel[0]
        self.mid_rows = np.unique(self.mid_of)
        free = [mode == "shared" and condition_free(c, cols) for c in cands]
        self.law = [mode == "shared" and not f and moisture_law(c, cols) for c, f in zip(cands, free)]
        self.emulated = [f or m for f, m in zip(free, self.law)]
        self.seeds = [1 if f else None for f in free]
        self.cand_seeds = cand_seeds
        self._law_nodes(s, cols)
        self.info: list[dict] = [{} for _ in cands]

    def _law_nodes(self, s, cols) -> None:
        """The conditions a moisture-reading candidate is simulated at: per group (test, response
        and every other condition column), the driest, the wettest and the one nearest the middle
        moisture (every condition of a group of three or fewer moistures). ``law_t[c]`` is
        condition c's position in its group's moisture range (0 driest, 1 wettest), ``law_nodes[c]``
        the group's three simulated rows (lo, mid, hi) or None where c itself is simulated."""
        C = len(s)
        self.law_nodes: list = [None] * C
        self.law_t = np.zeros(C)
        if "moisture" not in cols:
            self.law_rows = np.arange(C)
            return
        other = [c for c in cols if c != "moisture"]
        key = np.array(
            [
                "/".join(map(str, [row["test"], row["response"]] + [row[c] for c in other]))
                for _, row in s.iterrows()
            ]
        )
        H = s["moisture"].to_numpy(float)
        rows = []
        for g in dict.fromkeys(key):
            sel = np.flatnonzero(key == g)
            hs = np.unique(H[sel][np.isfinite(H[sel])])
            if len(hs) <= 3 or not np.all(np.isfinite(H[sel])):
                rows += list(sel)
                continue
            lo, hi = hs[0], hs[-1]
            mid = hs[1:-1][int(np.argmin(np.abs(hs[1:-1] - 0.5 * (lo + hi))))]
            node = [int(sel[np.flatnonzero(H[sel] == v)[0]]) for v in (lo, mid, hi)]
            rows += node
            for c in sel:
                self.law_t[c] = (H[c] - lo) / (hi - lo)
                if int(c) not in node:
                    self.law_nodes[c] = (node, np.array([lo, mid, hi]))
        self.law_rows = np.unique(np.array(rows, int))

    # -- the points ------------------------------------------------------------------------------
    def _cand_point(self, k: int, seeds=None) -> Point:
        c = self.cands[k]
        return Point(dict(self.theta) | {c.phi: c.step}, (c.effect_spec(),), (c.free(),), seeds)

    def base_points(self) -> list[Point]:
        t = self.theta
        return [Point(dict(t))] + [Point(dict(t) | {k: t[k] + self.h[k]}) for k in self.spec.free]

    def _seeds(self, k):
        """Candidate k's seeds: one more than settled for a condition-free one (1 at first), the
        screen's candidate seeds (default the spec's) otherwise."""
        return self.seeds[k] if self.emulated[k] and not self.law[k] else self.cand_seeds

    def _rows(self, k):
        if not self.emulated[k]:
            return None
        return self.ev.summary.loc[self.law_rows if self.law[k] else self.mid_rows]

    def batches(self, ks=None, base: bool = True) -> list:
        """[(points, rows)] the screen evaluates (candidates ``ks``, default all; ``base``: with
        the baseline's free-coefficient differences) and the order of the candidates in them."""
        ks = range(len(self.cands)) if ks is None else ks
        full = [k for k in ks if not self.emulated[k]]
        emul = [k for k in ks if self.emulated[k] and not self.law[k]]
        law = [k for k in ks if self.law[k]]
        b0 = self.base_points() if base else [Point(dict(self.theta), seeds=self.cand_seeds)]
        out = [(b0 + [self._cand_point(k, self.cand_seeds) for k in full], None)]
        if emul:
            rows = self.ev.summary.loc[self.mid_rows]
            seeds = max([self.spec.seeds] + [self.seeds[k] for k in emul])
            out.append(
                (
                    [Point(dict(self.theta), seeds=seeds)]
                    + [self._cand_point(k, self.seeds[k]) for k in emul],
                    rows,
                )
            )
        if law:
            rows = self.ev.summary.loc[self.law_rows]
            pts = [Point(dict(self.theta), seeds=self.cand_seeds)]
            out.append((pts + [self._cand_point(k, self.cand_seeds) for k in law], rows))
        return out

    # -- simulation ------------------------------------------------------------------------------
    def run(self) -> Screen:
        ev, p = self.ev, len(self.spec.free)
        full = [k for k in range(len(self.cands)) if not self.emulated[k]]
        vals = ev.values(self.batches(full)[0][0])  # the baseline, its differences, the full columns
        mean, sd, n = _stats(vals)
        self.eta0, self.values0 = mean[0], vals[0]
        self.u_sim = ev.sim_uncertainty(sd[0], n[0])
        self.sd1 = self.u_sim * np.sqrt(np.maximum(n[0], 1))
        hs = [self.h[k] for k in self.spec.free]
        self.dEta0 = np.stack([(mean[1 + i] - mean[0]) / hs[i] for i in range(p)], axis=1) if p else None
        return self.run_candidates(full_values=np.concatenate([vals[:1], vals[1 + p :]]))

    def run_candidates(self, eta0=None, dEta0=None, u_sim=None, n=None, full_values=None) -> Screen:
        """Simulate the candidates' columns. With ``eta0``, ``dEta0`` [C, p], ``u_sim`` and ``n``
        [C] (a baseline and free-coefficient sensitivities found elsewhere, e.g. a design's
        surrogate) the baseline is not differenced here: only the baseline runs the candidates
        are paired with."""
        if eta0 is not None:
            self.eta0 = np.asarray(eta0, float)
            self.dEta0 = None if dEta0 is None else np.asarray(dEta0, float)
            self.u_sim = np.asarray(u_sim, float)
            self.sd1 = self.u_sim * np.sqrt(np.maximum(np.asarray(n, float), 1))
        C, K = len(self.eta0), len(self.cands)
        self.dEtak, self.err, self.noise = np.zeros((C, K)), np.zeros((C, K)), np.zeros((C, K))
        full = [k for k in range(K) if not self.emulated[k]]
        if full:
            vals = full_values
            if vals is None:
                vals = self.ev.values(
                    [Point(dict(self.theta), seeds=self.cand_seeds)]
                    + [self._cand_point(k, self.cand_seeds) for k in full]
                )
            self._measure_full(full, vals)
        free = [k for k in range(K) if self.emulated[k] and not self.law[k]]
        if free:
            self._run_emulated(free)
        law = [k for k in range(K) if self.law[k]]
        if law:
            self._run_law(law)
        return self

    def _measure_full(self, ks, vals, how="every condition") -> None:
        """Columns ``ks`` from ``vals`` [1 + len(ks), C, S] (the baseline first): the paired
        difference of the means over the seeds both have (common random numbers)."""
        for j, k in enumerate(ks):
            s = self.cand_seeds or vals.shape[2]
            with np.errstate(invalid="ignore"):
                d = np.nanmean(vals[1 + j][:, :s], axis=1) - np.nanmean(vals[0][:, :s], axis=1)
            self.dEtak[:, k] = np.where(np.isfinite(d), d, 0.0) / self.cands[k].step
            self.err[:, k] = self.noise[:, k] = 0.0
            self._info(k, how, self.cand_seeds or self.spec.seeds, len(self.eta0))

    def _run_emulated(self, ks: list[int]) -> None:
        rows = self.ev.summary.loc[self.mid_rows]
        pts, _ = self.batches(ks)[-1]
        vals = self.ev.values(pts, rows)  # [1 + len(ks), M, S]
        v0 = vals[0]
        for j, k in enumerate(ks):
            c, s = self.cands[k], self.seeds[k]
            d = (vals[1 + j][:, :s] - v0[:, :s]) / c.step  # paired differences per seed [M, s]
            dmid, _, nd = _stats(d)
            noise = self._noise(d, dmid, nd, c.step, rows, self.mid_rows)
            self._emulate(k, dmid, noise)
            self._info(k, "one condition per test and setup, emulated elsewhere", s, len(self.mid_rows))

    def _run_law(self, ks: list[int]) -> None:
        """Moisture-reading candidates ``ks``: finite differences at the law rows (the driest,
        middle and wettest moisture of each group), the other conditions emulated along the
        moisture (:meth:`_emulate_law`)."""
        rows = self.ev.summary.loc[self.law_rows]
        pts, _ = self.batches(ks, base=False)[-1]
        vals = self.ev.values(pts, rows)  # [1 + len(ks), L, S]
        v0 = vals[0]
        for j, k in enumerate(ks):
            c = self.cands[k]
            s = vals.shape[2]
            d = (vals[1 + j][:, :s] - v0[:, :s]) / c.step
            dn, _, nd = _stats(d)
            noise = self._noise(d, dn, nd, c.step, rows, self.law_rows)
            self._emulate_law(k, np.where(np.isfinite(dn), dn, 0.0), noise)
            nodes = len(self.law_rows)
            self._info(k, "three moistures per test and setup, emulated between them", s, nodes)

    def _emulate_law(self, k: int, d: np.ndarray, noise: np.ndarray) -> None:
        """Column k at every condition from its sensitivities ``d`` [L] at the law rows and their
        noise [L]. A simulated condition keeps its own (error: its noise). Another one, at position
        t in its group's moisture range, gets the piecewise-linear interpolation between the
        simulated neighbours (weights w), whose error is

            e^2 = sum_j (w_j noise_j)^2 + (|delta| g(t))^2,

        delta = the middle's deviation from the chord between the extremes (the measured
        curvature), g(t) = |4 t (1 - t) - tent(t)| the gap between the quadratic through the three
        and the interpolation: the difference between two models of the same points taken as the
        model's misfit."""
        pos = {int(m): i for i, m in enumerate(self.law_rows)}
        for c in range(len(self.eta0)):
            if c in pos:
                self.dEtak[c, k] = d[pos[c]]
                self.err[c, k] = self.noise[c, k] = noise[pos[c]]
                continue
            node, hs = self.law_nodes[c]
            i = [pos[m] for m in node]
            dl, dm, dh = d[i]
            t = float(self.law_t[c])
            tm = (hs[1] - hs[0]) / (hs[2] - hs[0])
            w = (
                np.array([1 - t / tm, t / tm, 0.0])
                if t <= tm
                else np.array([0.0, (1 - t) / (1 - tm), (t - tm) / (1 - tm)])
            )
            self.dEtak[c, k] = float(w @ d[i])
            delta = dm - (dl + tm * (dh - dl))
            tent = t / tm if t <= tm else (1 - t) / (1 - tm)
            quad = t * (1 - t) / (tm * (1 - tm))  # 1 at the middle node, 0 at the extremes
            nz = math.sqrt(float(np.sum((w * noise[i]) ** 2)))
            self.noise[c, k] = nz
            self.err[c, k] = math.hypot(nz, abs(delta) * abs(quad - tent))

    def _noise(self, d, dmid, nd, step, rows, at) -> np.ndarray:
        """Finite-difference noise of the sensitivities at rows ``at`` [M]: the paired differences'
        scatter pooled per test and response (two seeds or more), else sqrt(2) sd_run / step."""
        M = len(at)
        out = np.sqrt(2.0) * self.sd1[at] / abs(step)
        if d.shape[1] < 2:
            return out
        grp = (rows["test"].astype(str) + "/" + rows["response"].astype(str)).to_numpy()
        for g in set(grp):
            sel = np.flatnonzero(grp == g)
            dev = np.where(np.isfinite(d[sel]), d[sel] - dmid[sel, None], 0.0)
            dof = float(np.sum(np.maximum(nd[sel] - 1, 0)))
            if dof > 0:
                out[sel] = math.sqrt(float(np.sum(dev**2)) / dof) / np.sqrt(np.maximum(nd[sel], 1))
        return out[:M]

    def _emulate(self, k: int, dmid: np.ndarray, noise: np.ndarray) -> None:
        """Column k from its mid-row sensitivities ``dmid`` [M] and their noise [M]."""
        pos = {int(m): i for i, m in enumerate(self.mid_rows)}
        hs = np.array([abs(self.h[q]) for q in self.spec.free])
        for c in range(len(self.eta0)):
            m = int(self.mid_of[c])
            jm, nm = dmid[pos[m]], noise[pos[m]]
            s, spread = 1.0, 0.0
            if c != m and self.dEta0 is not None:
                ref = self.dEta0[m]
                ok = (
                    (ref != 0)
                    & (np.abs(ref) > 2 * math.sqrt(2) * self.sd1[m] / hs)
                    & np.isfinite(self.dEta0[c])
                )
                ratios = self.dEta0[c, ok] / ref[ok]
                if ratios.size:
                    s = float(np.median(ratios))
                    spread = float(np.max(np.abs(ratios - s))) if ratios.size > 1 else abs(s - 1.0)
            self.dEtak[c, k] = jm * s
            self.noise[c, k] = nm * abs(s)
            self.err[c, k] = math.hypot(nm * s, jm * spread)

    def _info(self, k, how, seeds, conditions) -> None:
        from warpdem.calib.cost import run_keys

        n = len(run_keys(self.ev, [self._cand_point(k, self._seeds(k))], self._rows(k)))
        self.info[k] = {"screen": how, "seeds": seeds, "conditions_simulated": int(conditions), "runs": n}

    # -- refinement ------------------------------------------------------------------------------
    def add_seed(self, ks: list[int]) -> None:
        for k in ks:
            self.seeds[k] += 1
        self._run_emulated(ks)

    def measure_full(self, ks: list[int]) -> None:
        """Replace the emulated columns ``ks`` by finite differences at every condition."""
        for k in ks:
            self.emulated[k], self.law[k], self.seeds[k] = False, False, None
        pts = [Point(dict(self.theta), seeds=self.cand_seeds)] + [
            self._cand_point(k, self.cand_seeds) for k in ks
        ]
        self._measure_full(ks, self.ev.values(pts), "every condition (after an emulated screen)")

    def refine_batches(self, action: str, ks: list[int]) -> list:
        if action == "full column":
            pts = [Point(dict(self.theta), seeds=self.cand_seeds)]
            return [(pts + [self._cand_point(k, self.cand_seeds) for k in ks], None)]
        seeds = max([self.spec.seeds] + [self.seeds[k] + 1 for k in ks])
        pts = [Point(dict(self.theta), seeds=seeds)] + [self._cand_point(k, self.seeds[k] + 1) for k in ks]
        return [(pts, self.ev.summary.loc[self.mid_rows])]
