"""Topology search, the screen's linear car assembled rather than derived.

Every candidate of a search is the same car with a different strut network. Deriving each
candidate's equations of motion by Lagrange (SymPy) cost a 2-2-2 budget's quarter car a third
of its screen and the full car a third too; the linear car is instead assembled here from the
conventional car's linearisation, derived once per search (and process), and each network
element's incidence:

- the conventional damper at each place the candidate replaces is taken out (its damping set
  to 0), every other base element kept as linearised;
- each network element between ends ``a`` and ``b`` (a body corner, a wheel, a strut node) adds
  its coefficient times ``e e^T`` to the mass (an inerter ``b``), damping (a damper ``c``) or
  stiffness (a spring ``k``) matrix, ``e = d(a - b)/dq`` over the candidate's coordinates;
- each strut node's body adds its mass on its coordinate.

That is exact where the ends are linear in the coordinates (a strut between a body corner of
small angles and a wheel: ``e`` constant, no geometric stiffness of a preloaded spring), the
networks' laws are linear and the base car is linear (the screen's car: tyres that do not
lift off). Where any of that does not hold (an exact-angle body, a motion-ratio linkage, an
anti-roll bar candidate, a nonlinear base) :func:`assembled_car` returns None and the screen
derives the candidate as before. ``e`` and the base matrices are CasADi expressions of the
parameters (the geometry ``Lf``, ``tf`` and the static spring stay settable), so the screen's
gradient stays exact; ``tests/test_search_assembly.py`` compares the assembled and the derived
screens at every kind of place (1e-10 on the quarter car, 1e-7 on the full car).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["LinearCar", "assembled_car", "derived_car"]


@dataclass(frozen=True)
class LinearCar:
    """``M v' = -K q - C v + Bu u``, ``y = Cq q + Cv v + Du u``: CasADi expressions of the
    parameter vector ``p`` alone (the state and inputs at 0); ``A, B, Cy, Dy``: the state
    space where it was derived (a regular mass matrix), else None (the screen forms it)."""

    p: object
    param_names: tuple
    p0: np.ndarray
    M: object
    K: object
    C: object
    Bu: object
    Cq: object
    Cv: object
    Du: object
    coordinates: tuple
    input_names: tuple
    output_names: tuple
    A: object = None
    B: object = None
    Cy: object = None
    Dy: object = None


def derived_car(model) -> LinearCar:
    """The linearised car of ``model`` from its derived equations of motion (at the state 0,
    where the screen's linear car is linearised)."""
    import casadi as ca

    dyn = model.dynamics
    nx, nu, npar = dyn.nx, len(dyn.input_names), len(dyn.param_names)
    x, u, p = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", npar)
    n = nx // 2
    q, v = x[:n], x[n:]
    F, M = dyn.forcing(q, v, u, p), dyn.mass_matrix(q, p)
    y = dyn.outputs(x, u, p)
    at0 = ca.vertcat(x, u)
    zero = ca.DM.zeros(at0.shape[0])

    def z(e):
        return ca.substitute(e, at0, zero)

    f = dyn.rhs(x, u, p)
    return LinearCar(p=p, param_names=tuple(dyn.param_names), p0=np.array(dyn.parameter_vector(model.values), float),
                     M=z(M), K=z(-ca.jacobian(F, q)), C=z(-ca.jacobian(F, v)), Bu=z(ca.jacobian(F, u)),
                     Cq=z(ca.jacobian(y, q)), Cv=z(ca.jacobian(y, v)), Du=z(ca.jacobian(y, u)),
                     coordinates=tuple(model.topology.coordinates), input_names=tuple(dyn.input_names),
                     output_names=tuple(dyn.output_names), A=z(ca.jacobian(f, x)), B=z(ca.jacobian(f, u)),
                     Cy=z(ca.jacobian(y, x)), Dy=z(ca.jacobian(y, u)))


@dataclass(frozen=True)
class _Base:
    """The conventional car linearised once: its matrices as a CasADi function of its own
    parameter vector, the output rows a measure may use, and what it is made of."""

    fn: object            # casadi.Function p -> (M, K, C, Bu, Cq, Cv, Du)
    kept: list            # the rows of its outputs that are tyre loads and spring deflections
    param_names: tuple
    values: dict
    coordinates: tuple
    input_names: tuple
    output_names: tuple
    element_names: frozenset


_BASES: dict = {}


def _base(key, build) -> _Base | None:
    """The conventional car's linearisation, ``build()`` giving its model (cached per ``key``,
    the search's definition, in this process)."""
    import casadi as ca

    from damper_casadi.symbolic.elements import Damper, LinearDamperLaw, Spring, Tyre

    if key in _BASES:
        return _BASES[key]
    base_model = build()
    top = base_model.topology
    base = None
    if all(not isinstance(e, Damper) or (isinstance(e.law, LinearDamperLaw) and e.motion_ratio is None)
           for e in top.elements):
        car = derived_car(base_model)
        fn = ca.Function("base", [car.p], [car.M, car.K, car.C, car.Bu, car.Cq, car.Cv, car.Du])
        kept = [i for i, nm in enumerate(car.output_names)
                if any(nm == f"{e.name}.load" for e in top.elements if isinstance(e, Tyre))
                or any(nm == f"{e.name}.deflection" for e in top.elements if isinstance(e, Spring))]
        base = _Base(fn=fn, kept=kept, param_names=car.param_names, values=dict(base_model.values),
                     coordinates=car.coordinates, input_names=car.input_names,
                     output_names=tuple(car.output_names[i] for i in kept),
                     element_names=frozenset(e.name for e in top.elements))
    _BASES.clear()   # one search at a time per process
    _BASES[key] = base
    return base


_DERIVATIVES: dict = {}


def _gradient(d, q: tuple):
    """``d(d)/dq`` as a SymPy column, or None where ``d`` is not linear in ``q``. Each nonzero
    derivative is kept per expression and coordinate (the candidates of a search share their
    corners' and nodes' ends: SymPy's differentiation was a third of a full car candidate's
    assembly)."""
    import sympy as sp

    if len(_DERIVATIVES) > 20000:
        _DERIVATIVES.clear()
    fs = d.free_symbols
    grad = []
    for qi in q:
        if qi not in fs:
            grad.append(sp.S.Zero)
            continue
        key = (d, qi)
        if key not in _DERIVATIVES:
            _DERIVATIVES[key] = sp.diff(d, qi)
        grad.append(_DERIVATIVES[key])
    qs = set(q)
    return None if any(g.free_symbols & qs for g in grad) else sp.Matrix(grad)


_INCIDENCES: dict = {}


def _incidence(d, q: tuple, psym: dict):
    """The element's incidence ``d(d)/dq`` (a CasADi column of the candidate's parameters
    ``psym``), or None where ``d`` is not linear in ``q``: a constant column, or a CasADi function
    of the parameters it holds (a track, a motion ratio), kept per expression and coordinates
    (SymPy's matrix and its conversion were half of a full-car candidate's assembly)."""
    import casadi as ca

    from damper_casadi.emit.convert import matrix_to_casadi

    key = (d, q)
    if key not in _INCIDENCES:
        if len(_INCIDENCES) > 5000:
            _INCIDENCES.clear()
        grad = _gradient(d, q)
        if grad is None:
            _INCIDENCES[key] = None
        else:
            used = tuple(sorted(grad.free_symbols, key=lambda s: s.name))
            if not used:
                _INCIDENCES[key] = np.array([float(x) for x in grad], dtype=float).reshape(-1, 1)
            else:
                args = ca.SX.sym("a", len(used))
                fn = ca.Function("incidence", [args], [matrix_to_casadi(grad, {s: args[i] for i, s in enumerate(used)})])
                _INCIDENCES[key] = (used, fn)
    got = _INCIDENCES[key]
    if got is None or isinstance(got, np.ndarray):
        return None if got is None else ca.SX(ca.DM(got))
    used, fn = got
    return fn(ca.vertcat(*[psym[s] for s in used]))


def assembled_car(key, build_base, model, replaced: set) -> LinearCar | None:
    """The candidate ``model``'s linear car from the conventional candidate's (``build_base()``
    builds it the same way; cached per ``key``) and its networks' elements, or None where the
    assembly would not be exact (see the module's text). ``replaced``: the parameters of the
    conventional dampers the candidate's struts take the place of (``{"cf", "cr"}``)."""
    import casadi as ca
    import sympy as sp

    from damper_casadi.emit.convert import matrix_to_casadi
    from damper_casadi.symbolic.elements import Damper, Inerter, LinearDamperLaw, Spring

    base = _base(key, build_base)
    if base is None:
        return None
    top = model.topology
    names = tuple(s.name for s in top.parameter_symbols)
    p = ca.SX.sym("p", len(names))
    psym = {s: p[i] for i, s in enumerate(top.parameter_symbols)}
    coords = tuple(top.coordinates)
    cnames = [c.name for c in coords]
    if not {c.name for c in base.coordinates} <= set(cnames) or tuple(i.name for i in top.inputs) != base.input_names:
        return None
    n, nb = len(coords), len(base.coordinates)
    q = [c.symbol for c in coords]
    # the base's parameters: a replaced damper's at 0, the others the candidate's own (or, where
    # the candidate has no such parameter, the base's value)
    idx = {nm: i for i, nm in enumerate(names)}
    pb = ca.vertcat(*[0 if nm in replaced else (p[idx[nm]] if nm in idx else base.values[nm])
                      for nm in base.param_names])
    kept = base.kept
    Mb, Kb, Cb, Bub, Cqb, Cvb, Dub = base.fn(pb)
    # the base's coordinates among the candidate's (strut nodes may come between them)
    S = np.zeros((n, nb))
    for i, c in enumerate(base.coordinates):
        S[cnames.index(c.name), i] = 1.0
    M, K, C = (ca.mtimes([S, X, S.T]) for X in (Mb, Kb, Cb))
    Bu = ca.mtimes(S, Bub)
    Cq, Cv = ca.mtimes(Cqb[kept, :], S.T), ca.mtimes(Cvb[kept, :], S.T)
    Du = Dub[kept, :]
    base_params = set(base.param_names) - set(replaced)
    network = {s for s in top.parameter_symbols if s.name not in base_params}

    def incidence(a, b):
        return _incidence(sp.sympify(a) - sp.sympify(b), tuple(q), psym)

    seen_network = False
    for e in top.elements:
        if isinstance(e, Damper):
            if not isinstance(e.law, LinearDamperLaw) or e.motion_ratio is not None:
                return None                     # a damper whose force is not c times its velocity
            coef, target = e.law.c, "C"
        elif isinstance(e, Inerter):
            coef, target = e.inertance, "M"
        elif isinstance(e, Spring) and not e.angular:
            coef, target = e.k, "K"
        else:
            continue
        if not (sp.sympify(coef).free_symbols & network):
            if e.name not in base.element_names:
                return None                     # an element the base does not linearise
            continue
        g = incidence(e.a, e.b)
        if g is None:
            return None
        term = matrix_to_casadi(sp.Matrix([coef]), psym)[0] * ca.mtimes(g, g.T)
        if target == "M":
            M = M + term
        elif target == "C":
            C = C + term
        else:
            K = K + term
        seen_network = True
    nodes = {qi for qi, c in zip(q, coords) if c.name not in {b.name for b in base.coordinates}}
    for body in top.bodies:
        z = sp.sympify(body.z)
        if not (z.free_symbols & nodes):
            continue                            # a body of the base car, in its mass matrix
        g = incidence(body.z, 0)
        if g is None or body.rotations:
            return None
        M = M + matrix_to_casadi(sp.Matrix([body.mass]), psym)[0] * ca.mtimes(g, g.T)
    if not seen_network:
        return None
    p0 = np.array([float(model.values[nm]) for nm in names])
    return LinearCar(p=p, param_names=names, p0=p0, M=M, K=K, C=C, Bu=Bu, Cq=Cq, Cv=Cv, Du=Du, coordinates=coords,
                     input_names=base.input_names, output_names=base.output_names)
