"""Explain a located mismatch: fit candidate effects, judge them on held-out time, combine greedily.

For a set S of candidates, the target is the recorded torque minus the nominal rigid model minus
the effects the nominal has on and S does not refit; the parameters of S minimise the whitened
squared residual on the FIT blocks (bounded least squares, scipy's trust-region reflective;
exact for linear candidates, with re-evaluation for the others).  The decision uses the HOLD-OUT
blocks only, by a penalised criterion C = N_h log(SSE_h / N_h) + k log(N_f) (BIC form on
held-out data: SSE_h whitened, k fitted parameters, N_f fit samples).  95 % intervals come from
the Jacobian at the solution, s^2 (J^T J)^-1, s^2 inflated by (1 + rho)/(1 - rho) for the
residual's lag-1 autocorrelation rho; a parameter is identifiable when the half-width is under
15 % of its value.  Greedy search: add the candidate that lowers C most, keep it only if C drops
by more than GAIN; two sets whose C differ by less than GAIN are indistinguishable on this
recording.  Then backward: an effect whose removal raises C by less than GAIN (it no longer
pays, given the others) is dropped, and the kept chain refitted in order (stepwise selection).
The kept effects are reported best first: ordered by the rise of C when each alone is dropped from
the final set.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from robomould.master.detective.candidates import CANDIDATES, EXTENSIONS, Context, lookup

__all__ = ["Fit", "fit_set", "greedy", "GAIN", "IDENTIFIABLE"]

GAIN = 10.0          # criterion units (log-likelihood x 2): "strong" evidence in BIC terms
IDENTIFIABLE = 0.15


@dataclass
class Fit:
    """The fitted set ``names`` with parameters x (per candidate), their 95 % half-widths, the
    whitened residual (Nd, n) over all analysis samples, and the criterion."""

    names: tuple
    x: dict
    half: dict
    resid_w: np.ndarray
    criterion: float
    k: int
    params: dict = field(default_factory=dict)
    cov: dict = field(default_factory=dict)
    added: str = ""      # the candidate this greedy step added


def _target(ctx: Context, names) -> np.ndarray:
    """Recorded minus nominal rigid torque minus the nominal's effects that ``names`` do not refit
    (an effect is refit by its own candidate, an extension of it, or one that subsumes it)."""
    refit = set()
    for nm in names:
        c = lookup(nm)
        refit |= {c.effect, *c.subsumes}
    y = ctx.tau - ctx.tau_rigid
    for name in ctx.plant.on:
        c = CANDIDATES.get(name)
        if c is None or name in refit or c.applicable(ctx) is not None:
            continue
        if name == "joint_friction" and ctx.nominal_extension:
            c = EXTENSIONS[name]
        y = y - c.contribution(ctx, ctx.x_nominal(c))
    return y


def admissible(names, nm) -> tuple | None:
    """The set ``names`` with ``nm`` added (what it subsumes dropped), or None when a member
    already subsumes it or it is there."""
    c = lookup(nm)
    if nm in names or any(nm in lookup(o).subsumes for o in names):
        return None
    return tuple(o for o in names if o not in c.subsumes) + (nm,)


def criterion(resid_w, hold, fit, k) -> float:
    Nh = int(hold.sum()) * resid_w.shape[1]
    Nf = int(fit.sum()) * resid_w.shape[1]
    sse = float(np.sum(resid_w[hold] ** 2))
    return Nh * math.log(max(1e-300, sse / Nh)) + k * math.log(Nf)


def fit_set(ctx: Context, names, project: bool = True) -> Fit:
    """Fit the candidates ``names`` together (module doc); ``project``: in-model parameters made
    physically consistent after the fit (link_inertials' project()), so every set is judged with
    parameters a real robot can have."""
    names = tuple(names)
    fitm, hold = ctx.data.fit, ctx.data.hold
    s = ctx.sigma[None, :]
    y = _target(ctx, names)
    cands = [lookup(nm) for nm in names]
    plist = [c.params(ctx) for c in cands]
    sizes = [len(p) for p in plist]
    if sum(sizes) == 0:
        r = y / s
        return Fit(names, {}, {}, r, criterion(r, hold, fitm, 0), 0)
    cuts = np.cumsum([0] + sizes)
    lo = np.array([p.lo for ps in plist for p in ps])
    hi = np.array([p.hi for ps in plist for p in ps])
    scale = np.array([p.scale for ps in plist for p in ps])
    # start: each candidate's own start against the target, then the joint fit
    x0 = np.concatenate([c.initial(ctx, y) for c in cands])
    x0 = np.clip(x0, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))

    ig = names.index("drive_gain") if "drive_gain" in names else None

    def gains(x):
        """(n,) recorded / true torque per joint: a drive gain scales every other effect's torque too."""
        g = np.ones(ctx.plant.n)
        if ig is not None:
            for p, v in zip(plist[ig], x[cuts[ig]:cuts[ig + 1]]):
                g[p.index] = v
        return g

    # a recording-channel operator (torque_filter) acts on the torque of every other effect as well
    ich = next((i for i, c in enumerate(cands) if c.channel), None)

    def model(x):
        g = gains(x)
        out, rest = 0.0, 0.0
        for i, c in enumerate(cands):
            ci = c.contribution(ctx, x[cuts[i]:cuts[i + 1]])
            ci = ci if i == ig else ci * g[None, :]
            out = out + ci
            if i != ich:
                rest = rest + ci
        if ich is not None and not np.isscalar(rest):
            out = out + cands[ich].acts_on(ctx, rest, x[cuts[ich]:cuts[ich + 1]])
        return out

    def fun(x):
        return ((y - model(x)) / s)[fitm].ravel()

    def jac(x):
        g = gains(x)
        blocks = []
        for i, c in enumerate(cands):
            Jc = c.jacobian(ctx, x[cuts[i]:cuts[i + 1]])
            if i == ig:   # d/dg_j of g_j (tau_true + others)_j
                others = sum((cands[k].contribution(ctx, x[cuts[k]:cuts[k + 1]]) for k in range(len(cands))
                              if k != ig), np.zeros_like(y))
                Jc = Jc.copy()
                for col, p in enumerate(plist[ig]):
                    Jc[:, p.index, col] += others[:, p.index]
            else:
                Jc = Jc * g[None, :, None]
            blocks.append(Jc)
        if ich is not None and len(cands) > 1:
            xc = x[cuts[ich]:cuts[ich + 1]]
            for i in range(len(cands)):
                if i != ich:     # the filter passes each other effect's torque through it
                    blocks[i] = blocks[i] + cands[ich].acts_on(ctx, blocks[i], xc)
            rest = sum((cands[k].contribution(ctx, x[cuts[k]:cuts[k + 1]]) * (1.0 if k == ig else g[None, :])
                        for k in range(len(cands)) if k != ich), np.zeros_like(y))
            for col, p in enumerate(plist[ich]):   # and its own parameter moves what it does to them
                h = 1e-4 * max(abs(xc[col]), p.scale)
                xp, xm = xc.copy(), xc.copy()
                xp[col] += h
                xm[col] = max(p.lo, xm[col] - h)
                blocks[ich] = blocks[ich].copy()
                blocks[ich][:, :, col] += (cands[ich].acts_on(ctx, rest, xp) - cands[ich].acts_on(ctx, rest, xm)) \
                    / (xp[col] - xm[col])
        J = np.concatenate(blocks, axis=2)
        return -(J / s[:, :, None])[fitm].reshape(-1, J.shape[2])

    all_linear = all(c.linear for c in cands)
    x = None
    if all_linear and (ig is None or len(cands) == 1):   # linear: the unbounded least squares, kept when it is inside the bounds
        A = -jac(x0)
        xl = np.linalg.lstsq(A, fun(np.zeros_like(x0)), rcond=None)[0]
        if np.all(xl >= lo) and np.all(xl <= hi):
            x = xl
        else:
            x0 = np.clip(xl, lo + 1e-12 * (hi - lo), hi - 1e-12 * (hi - lo))
    if x is None:
        sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale=scale, method="trf",
                            max_nfev=50 if all_linear else 30, xtol=1e-10, ftol=1e-10)
        x = sol.x
    J = jac(x)
    if project and any(hasattr(c, "project") for c in cands):
        # in-model parameters kept physically consistent (link_inertials): projected in the fit's metric
        e0 = fun(x)
        s2p = float(e0 @ e0) / max(1, e0.size - x.size)
        # the metric of a block with the other parameters held (what the projection does): the inverse of
        # its own information J_b^T J_b, regularised in its own scales so that directions the data do not
        # resolve get a large variance and move freely (a pseudo-inverse would give them none)
        def covp_of(sl):
            Jb = J[:, sl] * scale[None, sl]
            A = Jb.T @ Jb
            Ai = np.linalg.inv(A + 1e-9 * np.trace(A) / A.shape[0] * np.eye(A.shape[0]))
            return s2p * scale[sl, None] * Ai * scale[None, sl]
        for i, c in enumerate(cands):
            if hasattr(c, "project"):
                sl = slice(cuts[i], cuts[i + 1])
                x[sl] = c.project(ctx, x[sl], covp_of(sl))
    r = (y - model(x)) / s
    k = x.size
    e = r[fitm]
    N = e.size
    rho = float(np.clip(np.sum(e[1:] * e[:-1]) / max(1e-300, np.sum(e * e)), 0.0, 0.95))
    s2 = float(np.sum(e * e)) / max(1, N - k) * (1 + rho) / (1 - rho)
    cov = s2 * np.linalg.pinv(J.T @ J)
    half = 1.96 * np.sqrt(np.maximum(0.0, np.diag(cov)))
    f = Fit(names, {nm: x[cuts[i]:cuts[i + 1]] for i, nm in enumerate(names)},
            {nm: half[cuts[i]:cuts[i + 1]] for i, nm in enumerate(names)}, r, criterion(r, hold, fitm, k), k)
    f.params = {nm: plist[i] for i, nm in enumerate(names)}
    f.cov = {nm: cov[cuts[i]:cuts[i + 1], cuts[i]:cuts[i + 1]] for i, nm in enumerate(names)}
    return f


def greedy(ctx: Context, max_effects: int = 4):
    """Greedy combination search (module doc).  Returns (nominal Fit, [kept Fits in order],
    {candidate: reason not applicable}, indistinguishable groups [[name, ...]])."""
    skipped = {nm: c.applicable(ctx) for nm, c in CANDIDATES.items()}
    pool = [nm for nm, why in skipped.items() if why is None]
    skipped = {nm: why for nm, why in skipped.items() if why is not None}
    nominal = fit_set(ctx, ())
    trials: dict[tuple, Fit] = {}
    step_of: dict[tuple, tuple] = {}     # trial set -> the set it grew from

    def search(pool):
        kept: list[Fit] = []
        current = nominal
        while len(kept) < max_effects:
            best = None
            for nm in pool:
                names = admissible(current.names, nm)
                if names is None:
                    continue
                f = fit_set(ctx, names)
                trials[names] = f
                step_of[names] = current.names
                f.added = nm
                if best is None or f.criterion < best.criterion:
                    best = f
            if best is None or best.criterion > current.criterion - GAIN:
                break
            kept.append(best)
            current = best
        # backward: an effect that no longer pays GAIN given the others (a flexible in-model candidate that
        # entered first and absorbed part of two effects, say) is dropped; the chain is then refitted in order
        dropped = False
        while len(current.names) > 1:
            best = None
            for nm in current.names:
                rest = tuple(o for o in current.names if o != nm)
                f = fit_set(ctx, rest)
                if f.criterion - current.criterion < GAIN and (best is None or f.criterion < best.criterion):
                    best = f
            if best is None:
                break
            current, dropped = best, True
        if dropped:
            kept, prev = [], ()
            for nm in current.names:
                step_of[prev + (nm,)] = prev
                prev = prev + (nm,)
                f = fit_set(ctx, prev)
                f.added = nm
                trials[prev] = f
                kept.append(f)
            current = kept[-1]
        return kept, current

    kept, current = search(pool)
    alt_group = None
    # a flexible in-model candidate (link_inertials: ~36 parameters) that entered first may have absorbed
    # parts of two physical effects the greedy path then never tries together: search again without it
    # and keep the better end (indistinguishable when within GAIN)
    flex = [nm for nm in current.names if hasattr(lookup(nm), "project")]
    if flex:
        kept2, current2 = search([nm for nm in pool if nm not in flex])
        if kept2 and current2.criterion < current.criterion:
            if current.criterion - current2.criterion < GAIN:
                alt_group = [kept2[0].added, kept[0].added]
            kept, current = kept2, current2
        elif kept2 and current2.criterion - current.criterion < GAIN:
            alt_group = [kept[0].added, kept2[0].added]
    # refinements ("Stribeck only if the data ask"): kept only when they pay on the hold-out again
    for base, ext in EXTENSIONS.items():
        if base in current.names and ext.applicable(ctx) is None:
            f = fit_set(ctx, tuple(ext.name if o == base else o for o in current.names))
            if f.criterion < current.criterion - GAIN:
                f.added = ext.name
                kept.append(f)
                current = f
    # findings best first: by what each adds to the final set (the criterion's rise when it alone is
    # dropped), not by the order they entered -- a small one-parameter effect that mimics part of a
    # larger one may enter first and still matter least
    if len(current.names) > 1:
        rise = {}
        for nm in current.names:
            rest = tuple(o for o in current.names if o != nm)
            rise[nm] = (trials.get(rest) or fit_set(ctx, rest)).criterion - current.criterion
        order = tuple(sorted(current.names, key=lambda nm: -rise[nm]))
        if order != current.names:
            kept, prev = [], ()
            for nm in order:
                if prev + (nm,) not in step_of:
                    step_of[prev + (nm,)] = prev
                prev = prev + (nm,)
                f = trials.get(prev) or fit_set(ctx, prev)
                f.added = nm
                trials[prev] = f
                kept.append(f)
            current = kept[-1]
    groups = []
    for i, f in enumerate(kept):
        added = f.names[-1]
        before = step_of.get(f.names)
        if before is None:
            continue
        rivals = [names[-1] for (names, g) in trials.items() if step_of[names] == before and names[-1] != added
                  and g.criterion - f.criterion < GAIN]
        if rivals:
            groups.append([added] + rivals)
    if alt_group and alt_group[0] != alt_group[1] and alt_group not in groups:
        groups.insert(0, alt_group)
    return nominal, kept, skipped, groups
