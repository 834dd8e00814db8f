"""The objective's building blocks: the term registry, a term bound to a problem
(:class:`BoundTerm`), the least-squares terms of model outputs (``load_transfer``,
``sum_of_squares``, ``axle_load_transfer``), your own :class:`CallableTerm`, an
:class:`Objective` of weighted terms, the problem-file reader of terms, and
:class:`BoundObjective` (all terms of a problem as one per-sample function for the NLP).
The families of physical terms live beside it (``grip.py``, ``ride.py``) and register
themselves by kind; the package docstring lists every kind."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Callable, ClassVar

import casadi as ca
import numpy as np

from damper_casadi.errors import DamperCasadiError

if TYPE_CHECKING:
    from damper_casadi.catalog import Model

#: kind -> Term class
TERM_KINDS: dict[str, type] = {}


class ObjectiveError(DamperCasadiError):
    """An objective term cannot be built for this problem, or its description is wrong."""


def register(cls):
    """Class decorator: make a Term subclass available by its ``kind``."""
    TERM_KINDS[cls.kind] = cls
    return cls


@dataclass
class SampleContext:
    """What a term's per-sample expression may use (CasADi SX)."""

    x: ca.SX
    u: ca.SX
    p: ca.SX
    d: ca.SX  # this term's data rows at the sample
    model: Model
    #: the dynamics ``x`` is a state of: the model's, or with the problem's signal filters
    #: appended (:attr:`FitProblem.dynamics <damper_casadi.fit.problem.FitProblem.dynamics>`)
    dynamics: object = None

    @property
    def dyn(self):
        return self.dynamics if self.dynamics is not None else self.model.dynamics

    def output(self, name: str) -> ca.SX:
        """A model output (or a signal filter's output) at the sample."""
        dyn = self.dyn
        return dyn.outputs(self.x, self.u, self.p)[dyn.output_index(name)]

    def accelerations(self) -> ca.SX:
        """The model's coordinates' accelerations at the sample (its own coordinates only)."""
        n = len(self.model.topology.coordinates)
        dyn = self.dyn
        m = dyn.nx // 2
        return dyn.rhs(self.x, self.u, self.p)[m:m + n]

    def input(self, name: str) -> ca.SX:
        return self.u[list(self.dyn.input_names).index(name)]


@dataclass
class BoundTerm:
    """A term prepared for one problem: per-sample data and expressions, and how the sums
    become the term's value.

    Attributes
    ----------
    label : str
    unit : str
    sense : int
        +1 to minimise, -1 to maximise.
    least_squares : bool
        The value is ``sqrt`` of a sum of squares: alone it is minimised as that sum.
    data : array (nd, n_samples)
    contributions : callable(SampleContext) -> (c, signal)
        ``c`` the per-sample contributions (SX vector), ``signal`` one SX scalar to plot.
    value : callable(S, n_samples, m) -> value
        ``m`` is ``numpy`` or ``casadi``.
    signal_label, signal_unit : str
    residuals : callable(SampleContext) -> list of SX, optional
        A least-squares term's per-sample residuals, whose squares sum to its contribution
        ``c`` (what the Gauss-Newton Hessian is made of: ``hessian = "gauss-newton"``).
    """

    term: "Term"
    label: str
    unit: str
    sense: int
    least_squares: bool
    data: np.ndarray
    contributions: Callable
    value: Callable
    signal_label: str = ""
    signal_unit: str = ""
    residuals: Callable | None = None

    @property
    def sum_of_squares(self) -> bool:
        """A sum of squares to minimise, with its residuals: what the Gauss-Newton Hessian serves."""
        return self.least_squares and self.sense > 0 and self.residuals is not None

    def nlp_form(self, v):
        """The quantity minimised when this term is the only one."""
        if self.least_squares:
            return v * v
        return self.sense * v


@dataclass(frozen=True)
class Term:
    """Base class of objective terms (see the module docstring).

    Parameters
    ----------
    weight : float
        Its weight in a sum of terms (positive).
    """

    kind: ClassVar[str] = ""
    unit: ClassVar[str] = ""
    sense: ClassVar[str] = "min"
    #: measured from the static equilibrium at the start values: only damper-law parameters
    #: and inertances may be free (see ``_rate_only``)
    static_reference: ClassVar[bool] = False
    weight: float = 1.0

    def __post_init__(self) -> None:
        w = self.weight
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(w) or w <= 0:
            raise ObjectiveError(f"objective term '{self.kind}': weight = {w!r} must be a positive finite number")

    @property
    def label(self) -> str:
        return self.kind

    def filters(self, model) -> tuple:
        """The signal filters this term's samples need integrated with the car
        (:class:`~damper_casadi.emit.filtered.SignalFilter`: a frequency weighting's states);
        none by default. A problem appends every term's to its dynamics."""
        return ()

    def bind(self, problem) -> BoundTerm:  # pragma: no cover - abstract
        """The term made concrete for one problem (its outputs, data and per-sample
        contributions, :class:`BoundTerm`); a term kind implements it.

        Parameters
        ----------
        problem : FitProblem
            The problem whose model and lap the term is evaluated on.
        """
        raise NotImplementedError


def _need_outputs(problem, names, term: str) -> None:
    have = problem.dynamics.output_names
    missing = [n for n in names if n not in have]
    if missing:
        raise ObjectiveError(
            f"objective term '{term}' needs output(s) {', '.join(missing)}, which model '{problem.model.name}' "
            f"does not have; outputs: {', '.join(have)}"
        )


def _rate_only(problem, term: str, what: str) -> None:
    """Refuse free parameters that move the static equilibrium this term measures against."""
    from damper_casadi.analysis.rootlocus import rate_parameters

    rate = rate_parameters(problem.model)
    moving = [f.name for f in problem.free if f.name not in rate]
    if moving:
        raise ObjectiveError(
            f"objective term '{term}' measures {what} from the static equilibrium at the start values, which "
            f"free parameter(s) {', '.join(moving)} would move; free only damper-law parameters and inertances "
            f"with this term"
        )


def _static(problem):
    """(state, outputs) at static equilibrium with zero inputs, at the problem's start values."""
    from damper_casadi.simulate import initial_state

    model = problem.model
    vals = problem.start_values()
    x0 = initial_state(model, vals)
    dyn = model.dynamics
    y0 = np.array(dyn.outputs(x0, np.zeros(len(dyn.input_names)), dyn.parameter_vector(vals))).ravel()
    return x0, y0


# --- least-squares terms on outputs -------------------------------------------------------


@register
@dataclass(frozen=True)
class SumOfSquares(Term):
    """``sqrt(sum_i y_i^2)`` of model output ``output`` (least squares)."""

    kind: ClassVar[str] = "sum_of_squares"
    output: str = "dW"

    @property
    def label(self) -> str:
        return f"||{self.output}||"

    def bind(self, problem) -> BoundTerm:
        _need_outputs(problem, [self.output], self.kind)
        dyn = problem.model.dynamics
        unit = dyn.output_units[dyn.output_index(self.output)]

        def contributions(ctx):
            y = ctx.output(self.output)
            return y * y, y

        return BoundTerm(self, self.label, unit, +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0]), self.output, unit,
                         residuals=lambda ctx: [ctx.output(self.output)])


@register
@dataclass(frozen=True)
class LoadTransfer(SumOfSquares):
    """The thesis's objective: the weight-transfer norm ``||dW||`` [N] (Eq. 4.11)."""

    kind: ClassVar[str] = "load_transfer"
    unit: ClassVar[str] = "N"
    output: str = "dW"

    @property
    def label(self) -> str:
        return "||dW||"


@register
@dataclass(frozen=True)
class AxleLoadTransfer(Term):
    """Front and rear lateral load transfers separately: ``sqrt(sum dWf^2 + dWr^2)`` [N]
    (``axle = "both"``), or one axle's (least squares). Needs outputs ``dW_front`` and
    ``dW_rear``."""

    kind: ClassVar[str] = "axle_load_transfer"
    unit: ClassVar[str] = "N"
    axle: str = "both"

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.axle not in ("both", "front", "rear"):
            raise ObjectiveError(f"objective term 'axle_load_transfer': axle = {self.axle!r}; allowed: both, front, "
                                 f"rear")

    @property
    def label(self) -> str:
        return "axle load transfer" + ("" if self.axle == "both" else f" ({self.axle})")

    def bind(self, problem) -> BoundTerm:
        names = {"both": ["dW_front", "dW_rear"], "front": ["dW_front"], "rear": ["dW_rear"]}[self.axle]
        _need_outputs(problem, names, self.kind)

        def contributions(ctx):
            ys = [ctx.output(n) for n in names]
            return sum(y * y for y in ys), ca.sqrt(sum(y * y for y in ys))

        return BoundTerm(self, self.label, "N", +1, True, np.zeros((0, problem.n_samples)), contributions,
                         lambda S, n, m: m.sqrt(S[0]), "|dW_axle|", "N",
                         residuals=lambda ctx: [ctx.output(n) for n in names])


@dataclass(frozen=True)
class CallableTerm(Term):
    """An objective term of your own, from a Python function of the outputs.

    Your own term: ``fn(outputs)`` gives a per-sample scalar from a dict of the named
    model outputs (CasADi expressions: use arithmetic and ``casadi`` functions such as
    ``ca.sqrt``, ``ca.tanh``); ``aggregate = "rms"`` takes the RMS over the samples (least
    squares), ``"mean"`` the mean. ``sense = "max"`` maximises it.

    Parameters
    ----------
    weight : float
        The term's weight when combined with others.
    fn : callable
        ``fn(outputs) -> expression``: the per-sample value from a dict of named outputs.
    outputs : tuple of str
        The model outputs ``fn`` reads (``damper-casadi models MODEL`` lists them).
    name, unit : str
        How the term is reported.
    aggregate : {"rms", "mean"}
    sense : {"min", "max"}

    Examples
    --------
    The RMS difference of the front tyres' loads::

        CallableTerm(fn=lambda y: y["tyre_lf.load"] - y["tyre_rf.load"],
                     outputs=("tyre_lf.load", "tyre_rf.load"), name="front_split", unit="N")
    """

    kind: ClassVar[str] = "callable"
    fn: Callable | None = None
    outputs: tuple = ()
    name: str = "user"
    unit_: str = ""
    aggregate: str = "rms"
    sense_: str = "min"

    def __post_init__(self) -> None:
        super().__post_init__()
        if not callable(self.fn):
            raise ObjectiveError("CallableTerm: fn must be a function of a dict of outputs")
        if self.aggregate not in ("rms", "mean"):
            raise ObjectiveError(f"CallableTerm: aggregate = {self.aggregate!r}; allowed: rms, mean")
        if self.sense_ not in ("min", "max"):
            raise ObjectiveError(f"CallableTerm: sense = {self.sense_!r}; allowed: min, max")

    @property
    def label(self) -> str:
        return self.name

    def bind(self, problem) -> BoundTerm:
        """The callable bound to a problem.

        The callable bound to ``problem``: its outputs checked, the function evaluated on
        them at every sample.

        Parameters
        ----------
        problem : FitProblem
            The problem whose model gives the outputs.
        """
        _need_outputs(problem, list(self.outputs), self.name)
        rms = self.aggregate == "rms"

        fn = self.fn
        assert fn is not None  # (checked callable in __post_init__)

        def contributions(ctx):
            r = fn({n: ctx.output(n) for n in self.outputs})
            return (r * r if rms else r), r

        value = (lambda S, n, m: m.sqrt(S[0] / n)) if rms else (lambda S, n, m: S[0] / n)
        return BoundTerm(self, self.name, self.unit_, +1 if self.sense_ == "min" else -1, rms,
                         np.zeros((0, problem.n_samples)), contributions, value, self.name, self.unit_,
                         residuals=(lambda ctx: [fn({n: ctx.output(n) for n in self.outputs})]) if rms else None)


# --- the objective --------------------------------------------------------------------------


@dataclass(frozen=True)
class Objective:
    """The terms a fit minimises (the package docstring says how several combine).

    Parameters
    ----------
    terms : tuple of Term
        One or more terms (``LoadTransfer()``, ``Grip()``, ``Comfort(weight=0.2)``,
        :class:`CallableTerm`, ...); the default is the thesis's ``||dW||``.
    """

    terms: tuple = (LoadTransfer(),)

    def __post_init__(self) -> None:
        terms = tuple(self.terms)
        if not terms:
            raise ObjectiveError("an objective needs at least one term")
        for t in terms:
            if not isinstance(t, Term):
                raise ObjectiveError(f"objective term {t!r} is not a Term")
        labels = [t.label for t in terms]
        twice = sorted({x for x in labels if labels.count(x) > 1})
        if twice:  # each term is reported (and bounded, and plotted) by its label
            raise ObjectiveError(f"objective: {len(terms)} terms but the term '{twice[0]}' appears "
                                 f"{labels.count(twice[0])} times; give it once (its weight sets its share) or "
                                 f"with options that make it another measure")
        object.__setattr__(self, "terms", terms)

    @classmethod
    def of(cls, what) -> "Objective":
        """An Objective from an Objective, a Term, a list of Terms or an output name."""
        if isinstance(what, Objective):
            return what
        if what is None:
            return cls()
        if isinstance(what, Term):
            return cls((what,))
        if isinstance(what, str):
            return cls((LoadTransfer(),)) if what == "dW" else cls((SumOfSquares(output=what),))
        return cls(tuple(what))

    @property
    def single(self) -> bool:
        return len(self.terms) == 1

    def is_thesis(self) -> bool:
        """Whether this is the thesis's objective alone.

        Whether this is the thesis's objective alone: ``||dW||``, the sum of squares of
        the weight transfer ``dW``."""
        return self.single and isinstance(self.terms[0], SumOfSquares) and self.terms[0].output == "dW"


def parse_objective(table, where: str, relative_to: Path | None = None) -> Objective:
    """A problem file's ``[objective]`` table: ``output = NAME``, ``kind = KIND`` (with that
    kind's options), or ``terms = [{ kind = ..., weight = ..., ... }, ...]``."""
    if not isinstance(table, dict):
        raise ObjectiveError(f"{where}: 'objective' must be a table ([objective])")
    keys = set(table)
    if not keys:
        return Objective()
    if keys == {"output"}:
        out = table["output"]
        if not isinstance(out, str) or not out:
            raise ObjectiveError(f"{where}: [objective] output = {out!r} must name a model output")
        return Objective.of(out)
    if "terms" in table:
        if keys != {"terms"}:
            raise ObjectiveError(f"{where}: [objective] terms = [...] stands alone; also found "
                                 f"{', '.join(sorted(keys - {'terms'}))}")
        terms = table["terms"]
        if not isinstance(terms, list) or not terms or not all(isinstance(t, dict) for t in terms):
            raise ObjectiveError(f"{where}: [objective] terms must be a non-empty list of tables "
                                 f"{{ kind = ..., weight = ... }}")
        parsed = tuple(_term(t, f"{where}: [objective] terms[{i}]", relative_to) for i, t in enumerate(terms))
        try:
            return Objective(parsed)
        except ObjectiveError as e:
            raise ObjectiveError(f"{where}: [objective] terms: {e}") from None
    if "kind" in table:
        return Objective((_term(table, f"{where}: [objective]", relative_to),))
    raise ObjectiveError(f"{where}: [objective] needs output = NAME, kind = KIND or terms = [...]; got "
                         f"{', '.join(sorted(keys))}")


def term_from_dict(d: dict, where: str = "objective term", relative_to: Path | None = None) -> Term:
    return _term(d, where, relative_to)


def _term(d: dict, where: str, relative_to: Path | None) -> Term:
    import dataclasses

    d = dict(d)
    kind = d.pop("kind", None)
    if not isinstance(kind, str) or kind not in TERM_KINDS:
        raise ObjectiveError(f"{where}: kind = {kind!r}; allowed: {', '.join(sorted(TERM_KINDS))}")
    cls = TERM_KINDS[kind]
    allowed = {f.name for f in dataclasses.fields(cls) if f.init and f.name != "relative_to"}
    bad = sorted(set(d) - allowed)
    if bad:
        raise ObjectiveError(f"{where}: {kind} has no option(s) {', '.join(bad)}; options: "
                             f"{', '.join(sorted(allowed))}")
    if "weight" in d:
        w = d["weight"]
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not math.isfinite(float(w)) or w <= 0:
            raise ObjectiveError(f"{where}: weight = {w!r} must be a positive finite number")
        d["weight"] = float(w)
    for k in ("x", "y"):
        if k in d and isinstance(d[k], str):
            from damper_casadi.params import ParamSpec, parse_value

            d[k] = parse_value(Path(where), "objective", k, d[k], ParamSpec(k, "length", f"offset {k}", "any"),
                               "si")[0]
    for k in ("front", "rear", "tyres", "springs"):
        if k in d:
            if not isinstance(d[k], list) or not all(isinstance(x, str) for x in d[k]):
                raise ObjectiveError(f"{where}: {k} must be a list of element names")
            d[k] = tuple(d[k])
    for k, v in d.items():
        f = next(f for f in dataclasses.fields(cls) if f.name == k)
        t = f.type if isinstance(f.type, str) else getattr(f.type, "__name__", "")
        if t == "float" and (isinstance(v, bool) or not isinstance(v, (int, float))):
            raise ObjectiveError(f"{where}: {k} = {v!r} must be a number")
        if t in ("str", "str | None") and not isinstance(v, str):
            raise ObjectiveError(f"{where}: {k} = {v!r} must be a string")
    if relative_to is not None and "relative_to" in {f.name for f in dataclasses.fields(cls)}:
        d["relative_to"] = str(relative_to)  # a term that reads files (grip's .tir) finds them beside the problem
    try:
        return cls(**d)
    except ObjectiveError as e:
        raise ObjectiveError(f"{where}: {e}") from None
    except DamperCasadiError as e:
        raise ObjectiveError(f"{where}: {e}") from None


# --- an objective bound to a problem ---------------------------------------------------------


class BoundObjective:
    """A problem's objective terms (and the terms its constraints bound), bound: the
    per-sample function of all of them, their data, and how the sums become values and the
    quantity the NLP minimises.

    Parameters
    ----------
    problem : FitProblem
    extra : sequence of Term
        Terms evaluated too but not in the objective (epsilon constraints).
    """

    def __init__(self, problem, extra=()):
        from damper_casadi.emit.dynamics import SX_OPTIONS

        self.problem = problem
        self.objective = problem.objective_terms
        self.n_samples = problem.n_samples
        self.terms = [t.bind(problem) for t in self.objective.terms]
        self.extra = [t.bind(problem) for t in extra]
        self.all = self.terms + self.extra
        mask = problem.objective_mask()
        self.masked = bool(np.any(mask == 0))  # a settling window: contributions there count zero
        self.n_counted = int(mask.sum())
        rows = [b.data for b in self.all] + ([mask[None, :]] if self.masked else [])
        self.data = np.vstack(rows) if any(r.shape[0] for r in rows) else np.zeros((0, self.n_samples))
        for b in self.all:
            if b.data.shape[1] != self.n_samples:
                raise ObjectiveError(f"objective term '{b.label}': data for {b.data.shape[1]} samples, the lap "
                                     f"has {self.n_samples}")
        dyn = problem.dynamics
        self.nd = self.data.shape[0]
        x = ca.SX.sym("x", dyn.nx)
        u = ca.SX.sym("u", len(dyn.input_names))
        d = ca.SX.sym("d", self.nd)
        p = ca.SX.sym("p", len(dyn.param_names))
        cs, sig, rs = [], [], []
        k = 0
        for b in self.all:
            ctx = SampleContext(x, u, p, d[k:k + b.data.shape[0]], problem.model, dyn)
            c, s = b.contributions(ctx)
            cs.append(c * d[self.nd - 1] if self.masked else c)
            sig.append(s)
            if b.sum_of_squares:
                r = ca.vertcat(*b.residuals(ctx))
                rs.append(r * d[self.nd - 1] if self.masked else r)  # the mask is 0 or 1: (r m)^2 = r^2 m
            k += b.data.shape[0]
        self.sample = ca.Function("objective_sample", [x, u, d, p], [ca.vertcat(*cs), ca.vertcat(*sig)],
                                  ["x", "u", "d", "p"], ["c", "signal"], SX_OPTIONS)
        self.nc = len(self.all)
        #: every bound term is a sum of squares to minimise with its residuals: the fit may take
        #: the Gauss-Newton Hessian (the residuals' sizes, a row block per term, in ``residual_sizes``)
        self.gauss_newton = len(rs) == self.nc and self.nc > 0
        self.residual_sizes = [int(r.numel()) for r in rs] if self.gauss_newton else []
        self.residual = ca.Function("objective_residuals", [x, u, d, p], [ca.vertcat(*rs) if rs else ca.SX(0, 1)],
                                    ["x", "u", "d", "p"], ["r"], SX_OPTIONS)

    # --- values -----------------------------------------------------------------------------

    def values(self, S, m=np) -> list:
        """Every bound term's value from the sums ``S`` of the contributions over the samples."""
        return [b.value([S[i]], self.n_counted, m) for i, b in enumerate(self.all)]

    def nlp_objective(self, values, scales, m=np):
        """The quantity minimised (before normalisation): one term in its own form, several
        as ``sum w s v / |v(start)|`` over the sum of the weights."""
        if len(self.terms) == 1:
            return self.terms[0].nlp_form(values[0])
        wsum = sum(b.term.weight for b in self.terms)
        return sum(b.term.weight * b.sense * values[i] / scales[i] for i, b in enumerate(self.terms)) / wsum

    def reported(self, values, scales) -> float:
        """The objective as reported: one term's value (``||dW||`` [N] for the thesis's), or
        the weighted sum of the terms relative to their start values (dimensionless, lower
        is better)."""
        if len(self.terms) == 1:
            return float(values[0])
        return float(self.nlp_objective(values, scales, np))

    @property
    def label(self) -> str:
        if len(self.terms) == 1:
            return self.terms[0].label
        return "weighted objective"

    @property
    def unit(self) -> str:
        return self.terms[0].unit if len(self.terms) == 1 else ""

    @property
    def sense(self) -> int:
        """+1 when a lower reported value is better, -1 when higher is (one term to maximise)."""
        return self.terms[0].sense if len(self.terms) == 1 else +1

    # --- numeric evaluation ---------------------------------------------------------------------

    def _samples(self, X: np.ndarray, U: np.ndarray, p: np.ndarray):
        """(contributions, signals) at every sample of a trajectory; the mapped function is
        built once per length and the last three trajectories' values are kept (a solve asks
        for the start's and the optimum's values, then for both of their signals, and for the
        optimum's at half the step)."""
        key = (id(X), id(U), X.shape, np.asarray(p, dtype=float).tobytes())
        kept = self.__dict__.setdefault("_kept_samples", [])
        for k, kx, ku, out in kept:
            if k == key and kx is X and ku is U:
                return out
        maps = self.__dict__.setdefault("_maps", {})
        n = X.shape[0]
        if n not in maps:
            maps[n] = self.sample.map(n)
        C, Sg = maps[n](X.T, U.T, self.data, p)
        out = (np.asarray(C), np.asarray(Sg))
        kept.append((key, X, U, out))
        del kept[:-3]
        return out

    def sums(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The sums of the contributions over a trajectory (``X``: samples x nx, ``U``:
        samples x nu)."""
        return self._samples(X, U, p)[0].sum(axis=1)

    def signals(self, X: np.ndarray, U: np.ndarray, p: np.ndarray) -> np.ndarray:
        """(terms, samples): each bound term's per-sample signal (what its plot shows)."""
        return self._samples(X, U, p)[1]

    def evaluate(self, trajectory, values: dict) -> list[float]:
        """Every bound term's value on a simulated trajectory at parameter ``values``."""
        dyn = self.problem.dynamics
        p = dyn.parameter_vector(values)
        return [float(v) for v in self.values(self.sums(trajectory.x, trajectory.u, p))]
