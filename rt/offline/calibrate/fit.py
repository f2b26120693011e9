"""The fit: scipy.optimize.least_squares on the residuals of the fit crossings, the Jacobian by forward
differences evaluated in parallel (one simulation per crossing and column), confidence intervals and
correlations from the Jacobian at the optimum, and the identifiability of each knob.

Uncertainty: cov = s^2 (J^T J)^-1 with s^2 the (loss-weighted) residual variance, inflated by
(1 + rho) / (1 - rho) for the lag-1 autocorrelation rho of the residuals (an AR(1) effective sample size:
residuals 1 s apart are not independent). The 95 % interval is +-1.96 sigma.
A knob is reported not identifiable when the data do not constrain it: its Jacobian column is (nearly)
zero, its 95 % interval is wider than IDENT_REL of its value, or it correlates beyond IDENT_CORR with
another knob (only their combination is learnt).

Closure test (`closure`): the interval covers the noise, not what the replay chain itself does to an
estimate (the logged speed drives the model's speed loop, which lags it; the logged angles drive the
thrusters' slew). So the fitted model is itself "logged" on the fit crossings - its motor speeds and
angles become the references, its shaft power and speed the data - and fitted again from the estimate:
without any noise the chain should return the estimate; what it returns instead is the chain's bias at
this point. The stated tolerance of an estimate is its 95 % interval plus |that bias|.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

DIFF_STEP = 0.02     # forward-difference step of the multipliers (2 %; the fast step policy is smooth at it)
IDENT_REL = 0.5      # a 95 % half-width beyond 50 % of the value: not identifiable (assumption)
IDENT_CORR = 0.98    # |correlation| beyond this: only the combination is identifiable (assumption)
Z95 = 1.959964


class SerialMap:
    """Simulations one after the other in this process (no cluster)."""

    def __init__(self, windows):
        self.windows = windows

    def run(self, fn, jobs) -> list:
        return [fn(self.windows[i], *rest) for i, *rest in jobs]

    def close(self) -> None:
        pass


class DaskMap:
    """Simulations on a Dask cluster (the local one of `beips sweep`, rt.offline.studies.cluster): the
    crossing windows are scattered once, each job is one task."""

    def __init__(self, client, windows):
        self.client = client
        self.windows = client.scatter(list(windows), broadcast=True)

    def run(self, fn, jobs) -> list:
        futs = [self.client.submit(fn, self.windows[i], *rest, pure=False) for i, *rest in jobs]
        return self.client.gather(futs)

    def close(self) -> None:
        pass


@dataclass
class FitResult:
    x: np.ndarray
    x0: np.ndarray
    cost0: float
    cost: float
    nfev: int
    evaluations: int
    status: str                       # "converged", "budget" or "interrupted"
    message: str
    jac: np.ndarray | None
    resid: np.ndarray | None
    rho: float = 0.0
    estimates: list = field(default_factory=list)   # per knob: dict (value, ci95, se, identifiable, why)
    corr: list = field(default_factory=list)
    wall_s: float = 0.0
    closure_bias: np.ndarray | None = None          # the closure test's estimate minus this fit's (closure())


class Problem:
    """The residual function of the fit crossings for multipliers x of the knobs."""

    def __init__(self, knobs, params, crossings, executor, settings: dict, use_speed: bool, bar=None,
                 params_spec=None):
        from .knobs import changes
        self.knobs, self.params, self.cx, self.ex = knobs, params, crossings, executor
        self.spec = params_spec            # what the workers resolve (a parameter set does not pickle)
        self.settings, self.use_speed, self.bar = settings, use_speed, bar
        self._changes = changes
        self.evaluations = 0
        self.best = (math.inf, None, None)   # (cost, x, residuals) of the best point evaluated
        self._last = (None, None)

    def _jobs(self, xs):
        from .objective import simulate
        jobs = []
        for x in xs:
            ch = self._changes(self.params, self.knobs, x)
            for c in self.cx:
                jobs.append((c.index - 1, self.spec, ch, {**self.settings, "t": c.t}))
        return simulate, jobs

    def many(self, xs) -> list[np.ndarray]:
        """Residual vectors at each x of xs, all simulations in one parallel batch."""
        from .objective import residuals
        fn, jobs = self._jobs(xs)
        sims = self.ex.run(fn, jobs)
        out = []
        k = 0
        for x in xs:
            parts = [residuals(c, sims[k + j], self.use_speed) for j, c in enumerate(self.cx)]
            k += len(self.cx)
            r = np.concatenate(parts)
            out.append(r)
            cost = 0.5 * float(np.sum(_soft_l1(r ** 2)))
            if cost < self.best[0]:
                self.best = (cost, np.array(x, dtype=float), r)
        self.evaluations += len(xs)
        if self.bar is not None:
            self.bar.add(len(xs))
            self.bar.note(f"best cost {self.best[0]:.4g}")
        return out

    def fun(self, x) -> np.ndarray:
        if self._last[0] is not None and np.array_equal(self._last[0], x):
            return self._last[1]
        r = self.many([x])[0]
        self._last = (np.array(x, dtype=float), r)
        return r

    def jac(self, x, lo, hi) -> np.ndarray:
        """Forward differences, every column in one parallel batch (a step away from a bound goes back)."""
        f0 = self.fun(x)
        steps = []
        for i in range(len(x)):
            h = DIFF_STEP * max(abs(x[i]), 0.1)
            steps.append(h if x[i] + h <= hi[i] else -h)
        xs = [np.where(np.arange(len(x)) == i, x + steps[i], x) for i in range(len(x))]
        cols = self.many(xs)
        return np.column_stack([(c - f0) / h for c, h in zip(cols, steps)])


def _soft_l1(z):
    return 2.0 * (np.sqrt(1.0 + z) - 1.0)


def run_fit(problem: Problem, max_evals: int, x0=None) -> FitResult:
    """least_squares with bounds and the soft-L1 loss from x0 (default: the parameter set, all 1);
    Ctrl-C keeps the best point so far."""
    from scipy.optimize import least_squares
    knobs = problem.knobs
    x0 = np.ones(len(knobs)) if x0 is None else np.asarray(x0, dtype=float)
    lo = np.array([k.lo for k in knobs])
    hi = np.array([k.hi for k in knobs])
    t0 = time.perf_counter()
    r0 = problem.fun(x0)
    cost0 = 0.5 * float(np.sum(_soft_l1(r0 ** 2)))
    n = len(knobs)
    status, msg, jac, resid, x, nfev = "converged", "", None, None, x0, 0
    try:
        res = least_squares(problem.fun, x0, jac=lambda x: problem.jac(x, lo, hi), bounds=(lo, hi),
                            loss="soft_l1", f_scale=1.0, x_scale=1.0, xtol=1e-4, ftol=1e-6,
                            max_nfev=max(2, max_evals // (n + 1)))
        x, nfev, msg, jac, resid = res.x, res.nfev, res.message, res.jac, res.fun
        if res.status == 0:
            status = "budget"
    except KeyboardInterrupt:
        status, msg = "interrupted", "interrupted (Ctrl-C): the best point so far is kept"
        x, resid = (problem.best[1], problem.best[2]) if problem.best[1] is not None else (x0, r0)
    cost = 0.5 * float(np.sum(_soft_l1(resid ** 2)))
    out = FitResult(np.asarray(x), x0, cost0, cost, nfev, problem.evaluations, status, msg, jac, resid,
                    wall_s=time.perf_counter() - t0)
    return out


def uncertainty(fit: FitResult, knobs, n_channels: int, n_crossings: int) -> None:
    """Fill fit.estimates and fit.corr (module docstring); a fit without a Jacobian gets no interval."""
    from .objective import lag1
    if fit.jac is None:
        fit.estimates = [{"x": float(v), "ci95": None, "identifiable": None, "why": "no Jacobian (interrupted)"}
                         for v in fit.x]
        return
    J, r = np.asarray(fit.jac), np.asarray(fit.resid)
    m, n = J.shape
    w = 1.0 / np.sqrt(1.0 + r ** 2)                    # soft-L1 weights: the loss' Gauss-Newton scaling
    rw = r * np.sqrt(w)
    blocks = np.array_split(rw, max(1, n_crossings))
    fit.rho = float(np.clip(np.mean([lag1(b, n_channels) for b in blocks]), 0.0, 0.99))
    s2 = float(np.dot(rw, rw)) / max(1, m - n) * (1.0 + fit.rho) / (1.0 - fit.rho)
    jtj = J.T @ J
    cov = s2 * np.linalg.pinv(jtj)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    norms = np.linalg.norm(J, axis=0)
    d = np.where(se > 0, se, 1.0)
    corr = cov / np.outer(d, d)
    fit.corr = [[float(round(c, 4)) for c in row] for row in corr]
    for i, k in enumerate(knobs):
        why = []
        if norms[i] <= 1e-6 * max(norms.max(), 1e-300):
            why.append("the data do not respond to it (zero sensitivity)")
        elif Z95 * se[i] > IDENT_REL * abs(fit.x[i]):
            why.append(f"its 95 % interval (+-{100 * Z95 * se[i] / abs(fit.x[i]):.0f} %) is wider than "
                       f"{100 * IDENT_REL:.0f} % of the value")
        for j, k2 in enumerate(knobs):
            if j != i and abs(corr[i, j]) > IDENT_CORR:
                why.append(f"correlated {corr[i, j]:+.3f} with {k2.name}: only their combination is learnt")
        fit.estimates.append({"x": float(fit.x[i]), "se": float(se[i]), "ci95": float(Z95 * se[i]),
                              "identifiable": not why, "why": "; ".join(why)})


def closure(fit: FitResult, knobs, params, spec, crossings, settings: dict, use_speed: bool, make_executor,
            max_evals: int, bar=None) -> np.ndarray:
    """The closure test (module docstring): the re-fit's estimate minus fit.x."""
    import dataclasses

    from .knobs import changes
    from .objective import pseudo_log
    ch = changes(params, knobs, fit.x)
    ex = make_executor([c.window for c in crossings])
    logs = ex.run(pseudo_log, [(i, spec, ch, {**settings, "t": c.t}) for i, c in enumerate(crossings)])
    ccx = [dataclasses.replace(c, index=i + 1, window=lg["window"], p_exp=lg["p_exp"],
                               speed=None if c.speed is None else lg["speed"]) for i, (c, lg) in enumerate(zip(crossings, logs))]
    ex2 = make_executor([c.window for c in ccx])
    prob = Problem(knobs, params, ccx, ex2, settings, use_speed, bar, params_spec=spec)
    n = len(knobs)
    f2 = run_fit(prob, max(3 * (n + 1), max_evals // 2), x0=fit.x)
    fit.closure_bias = np.asarray(f2.x) - np.asarray(fit.x)
    return fit.closure_bias
