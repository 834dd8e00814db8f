"""Struts as text: two-terminal series-parallel networks of dampers, inerters and springs.

Grammar (whitespace is ignored)::

    network := term (("|" term)* | ("-" term)*)    # one operator per level
    term    := element | "(" network ")"
    element := "c" | "b" | "k" followed by an optional number (c, c2, b, k1, k2, ...)

``c`` is a damper (any registered damper law), ``b`` an inerter, ``k1``, ``k2`` ... extra
springs; ``|`` joins in parallel, ``-`` in series, and parentheses are required where the two
are mixed (``(c|b)-k1``, ``b|(c-k1)``). The static spring of the corner is always in parallel
with the strut and is not written.

The canonical form sorts the children of every ``|`` and ``-`` (a two-terminal network's
admittance does not depend on the order of its series or parallel parts) and numbers the
elements afresh in the order they then appear: ``k1-(b|c)`` and ``(c|b)-k2`` are both
``(b|c)-k1``. :func:`enumerate_networks` lists every distinct strut within a budget.

:meth:`Network.problems` is the structural filter: a strut whose parts merge into fewer
elements (two springs, dampers or inerters directly in series or parallel, a spring in
parallel with the whole strut, which is only a stiffer static spring) and a node held by springs
alone (it carries no damper or inerter: a floating node, the springs merge) are refused with
the reason. A node no spring holds (``c-b``, ``c-b-k1``) is a velocity-only node: no force
depends on its position, so its coordinate is marked ``held=False`` (its static position stays
at 0, the linear analyses drop it) and its mass carries no weight (which would make it creep
through the damper).

:meth:`Network.parts` wires a network between two points of a topology: its internal nodes
become coordinates, each with a node mass (the moving parts between two elements of a real
strut; ``0`` makes the network ideal, which the linear screen reduces exactly, see
:mod:`damper_casadi.analysis.descriptor`), and its elements get parameter names from the
corner's suffix (``c`` -> the damper law's ``c1f, c2f, vtf``; ``b`` -> ``bf``; ``k1`` -> ``k1f``).
:meth:`Network.admittance` is the network's admittance ``Y(s)`` (force over extension rate) of
linear elements, the frequency-domain formulation of the literature.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass
from typing import Callable

import sympy as sp

from damper_casadi.errors import DamperCasadiError

#: element letters and what they are
ELEMENT_KINDS = {"c": "damper", "b": "inerter", "k": "spring"}
OPERATORS = {"|": "parallel", "-": "series"}


class NetworkError(DamperCasadiError):
    """A strut string that does not parse, or a network the structural filter refuses."""


@dataclass(frozen=True)
class Leaf:
    kind: str  # "c", "b" or "k"


@dataclass(frozen=True)
class Combo:
    op: str  # "|" or "-"
    children: tuple


def _key(node) -> str:
    """The canonical text with the elements' numbers left out (the sort key)."""
    if isinstance(node, Leaf):
        return node.kind
    return "(" + node.op.join(_key(c) for c in node.children) + ")"


def _canon(node):
    if isinstance(node, Leaf):
        return node
    kids = []
    for c in (_canon(c) for c in node.children):
        if isinstance(c, Combo) and c.op == node.op:  # (a|b)|c is a|b|c
            kids.extend(c.children)
        else:
            kids.append(c)
    if len(kids) == 1:
        return kids[0]
    return Combo(node.op, tuple(sorted(kids, key=_key)))


def _leaves(node) -> list:
    if isinstance(node, Leaf):
        return [node]
    return [x for c in node.children for x in _leaves(c)]


class _Parser:
    TOKEN = re.compile(r"\s*(?:(?P<el>[A-Za-z_][A-Za-z_0-9]*)|(?P<op>[|\-()])|(?P<bad>\S))")

    def __init__(self, text: str):
        self.text = text
        self.tokens = []
        pos = 0
        while pos < len(text):
            m = self.TOKEN.match(text, pos)
            if m is None or m.end() == pos:  # only trailing whitespace is left
                break
            pos = m.end()
            if m.group("bad"):
                raise NetworkError(f"strut {text!r}: unexpected {m.group('bad')!r} at position {m.start('bad') + 1}; "
                                   f"allowed: elements c (damper), b (inerter), k1, k2, ... (springs), '|' "
                                   f"(parallel), '-' (series) and parentheses")
            tok = m.group("el") or m.group("op")
            self.tokens.append((tok, m.start("el") if m.group("el") else m.start("op")))
        self.i = 0

    def error(self, what: str) -> NetworkError:
        return NetworkError(f"strut {self.text!r}: {what}")

    def peek(self):
        return self.tokens[self.i][0] if self.i < len(self.tokens) else None

    def take(self):
        tok = self.tokens[self.i]
        self.i += 1
        return tok

    def network(self):
        first = self.term()
        op = None
        kids = [first]
        while self.peek() in ("|", "-"):
            tok, pos = self.take()
            if op is None:
                op = tok
            elif tok != op:
                raise self.error(f"'|' and '-' mixed at position {pos + 1} without parentheses; write e.g. "
                                 f"'(c|b)-k1' or 'c|(b-k1)'")
            kids.append(self.term())
        return first if op is None else Combo(op, tuple(kids))

    def term(self):
        tok = self.peek()
        if tok is None:
            raise self.error("ends where an element or '(' was expected")
        tok, pos = self.take()
        if tok == "(":
            inner = self.network()
            if self.peek() != ")":
                raise self.error(f"unbalanced parentheses: '(' at position {pos + 1} is never closed")
            self.take()
            return inner
        if tok in ("|", "-", ")"):
            raise self.error(f"{tok!r} at position {pos + 1} where an element or '(' was expected")
        m = re.fullmatch(r"([cbk])([0-9]*)", tok)
        if m is None:
            raise self.error(f"unknown element {tok!r} at position {pos + 1}; allowed: c (damper), b (inerter), "
                             f"k1, k2, ... (extra springs; the static spring is not written)")
        return Leaf(m.group(1))

    def parse(self):
        if not self.tokens:
            raise NetworkError(f"strut {self.text!r} is empty; e.g. 'c', 'c|b', '(c|b)-k1'")
        node = self.network()
        if self.i < len(self.tokens):
            tok, pos = self.tokens[self.i]
            if tok == ")":
                raise self.error(f"unbalanced parentheses: ')' at position {pos + 1} closes nothing")
            raise self.error(f"{tok!r} at position {pos + 1} follows a complete network")
        return node


def _text(node, counts: dict, totals: dict) -> str:
    if isinstance(node, Leaf):
        counts[node.kind] = counts.get(node.kind, 0) + 1
        n = counts[node.kind]
        if node.kind == "k" or totals[node.kind] > 1:
            return f"{node.kind}{n}"
        return node.kind
    return node.op.join(f"({_text(c, counts, totals)})" if isinstance(c, Combo) else _text(c, counts, totals)
                        for c in node.children)


@dataclass(frozen=True)
class Wire:
    """One element of a wired network: its letter, its number among its kind (1-based),
    its name in the canonical text and the nodes it joins (0: upper terminal, 1: lower, 2...:
    internal)."""

    kind: str
    index: int
    label: str
    a: int
    b: int


class Network:
    """A strut network in canonical form (use :func:`parse`)."""

    def __init__(self, root):
        self.root = _canon(root)
        leaves = _leaves(self.root)
        self.counts = {k: sum(1 for x in leaves if x.kind == k) for k in ELEMENT_KINDS}
        self.text = _text(self.root, {}, self.counts)
        self.n_nodes, self.wires = self._wire()

    def __repr__(self) -> str:
        return f"Network({self.text!r})"

    def __str__(self) -> str:
        return self.text

    def __eq__(self, other) -> bool:
        return isinstance(other, Network) and other.text == self.text

    def __hash__(self) -> int:
        return hash(self.text)

    @property
    def size(self) -> int:
        return sum(self.counts.values())

    @property
    def is_conventional(self) -> bool:
        """One damper, nothing else: the thesis's strut."""
        return self.text == "c"

    def _wire(self):
        wires: list[Wire] = []
        seen: dict[str, int] = {}
        n = [2]

        def go(node, a, b):
            if isinstance(node, Leaf):
                seen[node.kind] = seen.get(node.kind, 0) + 1
                i = seen[node.kind]
                label = f"{node.kind}{i}" if node.kind == "k" or self.counts[node.kind] > 1 else node.kind
                wires.append(Wire(node.kind, i, label, a, b))
            elif node.op == "|":
                for c in node.children:
                    go(c, a, b)
            else:
                ends = [a]
                for _ in node.children[:-1]:
                    ends.append(n[0])
                    n[0] += 1
                ends.append(b)
                for c, x, y in zip(node.children, ends, ends[1:]):
                    go(c, x, y)

        go(self.root, 0, 1)
        return n[0] - 2, tuple(wires)

    def node_elements(self, node: int) -> list[Wire]:
        return [w for w in self.wires if node in (w.a, w.b)]

    def problems(self) -> list[str]:
        """Why the structural filter refuses this strut (empty if it does not)."""
        out = []

        def go(node):
            if isinstance(node, Combo):
                kinds = [c.kind for c in node.children if isinstance(c, Leaf)]
                for k in ELEMENT_KINDS:
                    if kinds.count(k) > 1:
                        out.append(f"two {ELEMENT_KINDS[k]}s directly in {OPERATORS[node.op]} are one "
                                   f"{ELEMENT_KINDS[k]}")
                for c in node.children:
                    go(c)

        go(self.root)
        top = self.root
        if isinstance(top, Combo) and top.op == "|" and any(isinstance(c, Leaf) and c.kind == "k"
                                                            for c in top.children):
            out.append("a spring in parallel with the whole strut only adds to the static spring")
        if self.counts["c"] == 0:
            out.append("no damper: nothing dissipates energy (an undamped strut has no stationary response)")
        for node in range(2, 2 + self.n_nodes):
            kinds = {w.kind for w in self.node_elements(node)}
            joined = ", ".join(w.label for w in self.node_elements(node))
            if kinds == {"k"}:
                out.append(f"a floating node: the node between {joined} has only springs on it (no damper or "
                           f"inerter; the springs merge into one)")
        return out

    @property
    def held_nodes(self) -> frozenset:
        """The nodes (0, 1 the terminals, 2... internal) a chain of springs ties to a terminal;
        the internal nodes outside it are velocity-only."""
        held = {0, 1}
        grew = True
        while grew:
            grew = False
            for w in self.wires:
                if w.kind == "k" and (w.a in held) != (w.b in held):
                    held |= {w.a, w.b}
                    grew = True
        return frozenset(held)

    def reduced(self, rigid=(), removed=()) -> "Network | None":
        """The strut this one becomes with the elements labelled in ``rigid`` made rigid (a
        damper or spring at an upper bound that stiff) and those in ``removed`` taken out (an
        inerter at 0), in canonical form; None where nothing is left that transmits a force
        through a damper (a rigid path across the whole strut, or no damper left)."""
        it = iter(self.wires)
        RIGID, OPEN = "rigid", "open"

        def go(node):
            if isinstance(node, Leaf):
                w = next(it)
                return RIGID if w.label in rigid else OPEN if w.label in removed else node
            kids = [go(c) for c in node.children]
            if node.op == "|":
                if RIGID in kids:
                    return RIGID
                kids = [k for k in kids if k != OPEN]
                return OPEN if not kids else kids[0] if len(kids) == 1 else Combo("|", tuple(kids))
            if OPEN in kids:
                return OPEN
            kids = [k for k in kids if k != RIGID]
            return RIGID if not kids else kids[0] if len(kids) == 1 else Combo("-", tuple(kids))

        root = go(self.root)
        if root in (RIGID, OPEN):
            return None
        net = Network(root)
        return net if net.counts["c"] else None

    def admittance(self, values: dict, s=None):
        """The admittance ``Y(s)`` [N*s/m] (force over extension rate) of the network of linear
        elements with ``values`` (``{"c": ..., "b": ..., "k1": ...}`` by element label: damping
        [N*s/m], inertance [kg], stiffness [N/m]), as a SymPy rational function of ``s`` (or its
        value at a complex ``s``): a damper is ``c``, an inerter ``b s``, a spring ``k / s``;
        parallel admittances add, series ones add reciprocally."""
        x = sp.Symbol("s") if s is None else s
        it = iter(self.wires)

        def go(node):
            if isinstance(node, Leaf):
                w = next(it)
                v = values[w.label]
                return {"c": v, "b": v * x, "k": v / x}[w.kind]
            parts = [go(c) for c in node.children]
            if node.op == "|":
                return sum(parts[1:], parts[0])
            return 1 / sum((1 / p for p in parts[1:]), 1 / parts[0])

        y = go(self.root)
        return sp.cancel(sp.together(y)) if s is None else y

    def check(self) -> "Network":
        """``self``, or :class:`NetworkError` naming every structural problem."""
        probs = self.problems()
        if probs:
            raise NetworkError(f"strut {self.text!r} is refused: " + "; ".join(probs))
        return self

    # --- wiring into a topology -----------------------------------------------------------

    def parameter_names(self, suffix: str = "", damper_names: Callable[[str], list] | None = None) -> list[str]:
        """The parameters of the strut's elements with the corner's ``suffix`` (in wire order);
        ``damper_names(suffix)`` gives a damper law's names (default: a linear ``c``)."""
        names = []
        for w in self.wires:
            s = suffix if w.index == 1 else f"{suffix}_{w.index}"
            if w.kind == "c":
                names += damper_names(s) if damper_names else [f"c{s}"]
            elif w.kind == "b":
                names.append(f"b{s}")
            else:
                names.append(f"k{w.index}{suffix}")
        return names

    def parts(self, top, bottom, *, law: Callable[[str], object], suffix: str = "", tag: str = "",
              node_mass="m_node", where: str = "") -> "StrutParts":
        """Coordinates, bodies, elements and parameter descriptions of this strut between
        ``top`` (e.g. a body corner) and ``bottom`` (e.g. a wheel).

        Parameters
        ----------
        law : callable
            ``law(suffix) -> DamperLaw`` for each damper (its parameters carry ``suffix``;
            the second damper's ``suffix + "_2"``).
        suffix : str
            Parameter suffix of the corner (``"f"``, ``"r"``, ``""``).
        tag : str
            Element and node name tag (``"lf"``; ``""`` for a single strut).
        node_mass : str or expression
            The mass of each internal node [kg].
        """
        from damper_casadi.symbolic.elements import Body, Coordinate, Damper, Inerter, Spring, as_expr

        t = f"_{tag}" if tag else ""
        w_ = f" ({where})" if where else ""
        m = sp.Symbol(node_mass) if isinstance(node_mass, str) else node_mass
        held = self.held_nodes
        coords = tuple(Coordinate(f"node{i}{t}", role="other", held=i + 1 in held,
                                  description=f"strut node {i}{w_} ({self.text})"
                                  + ("" if i + 1 in held else "; held by no spring: only its velocity matters"))
                       for i in range(1, self.n_nodes + 1))
        ends = {0: as_expr(top), 1: as_expr(bottom)}
        ends.update({i + 2: c for i, c in enumerate(coords)})
        bodies = tuple(Body(f"node{i}{t}", m, coords[i - 1], weight=i + 1 in held) for i in range(1, self.n_nodes + 1))
        elements = []
        described = {}
        for w in self.wires:
            s = suffix if w.index == 1 else f"{suffix}_{w.index}"
            n = "" if w.index == 1 else f"_{w.index}"
            a, b = ends[w.a], ends[w.b]
            if w.kind == "c":
                elements.append(Damper(f"damper{t}{n}", a, b, law(s)))
            elif w.kind == "b":
                elements.append(Inerter(f"inerter{t}{n}", a, b, sp.Symbol(f"b{s}")))
                described[f"b{s}"] = ("inertance", f"strut inerter {w.label}{w_}", "nonnegative")
            else:
                name = f"k{w.index}{suffix}"
                elements.append(Spring(f"strut_spring{w.index}{t}", a, b, sp.Symbol(name)))
                described[name] = ("stiffness", f"strut spring {w.label}{w_}", "positive")
        if self.n_nodes:
            described[str(m)] = ("mass", "mass of each strut node (the moving parts between two elements; 0: ideal)",
                                 "nonnegative")
        return StrutParts(self, coords, bodies, tuple(elements), described)


@dataclass(frozen=True)
class StrutParts:
    """What :meth:`Network.parts` adds to a topology; ``parameters`` maps each new
    parameter (not the damper laws') to ``(kind, description, sign)``."""

    network: Network
    coordinates: tuple
    bodies: tuple
    elements: tuple
    parameters: dict


def parse(text: str, check: bool = True) -> Network:
    """The canonical :class:`Network` of a strut string; with ``check`` (default) the
    structural filter refuses what :meth:`Network.problems` names."""
    if isinstance(text, Network):
        return text.check() if check else text
    if not isinstance(text, str):
        raise NetworkError(f"a strut is a string such as 'c|b', not {type(text).__name__}")
    net = Network(_Parser(text).parse())
    return net.check() if check else net


def _shapes(kinds: tuple) -> set:
    """Every canonical network (as its root) with exactly this multiset of leaves."""
    if len(kinds) == 1:
        return {Leaf(kinds[0])}
    out = set()
    items = list(kinds)
    n = len(items)
    # split into two non-empty groups (a binary tree; flattening in _canon makes n-ary ones)
    for r in range(1, n // 2 + 1):
        for left_idx in itertools.combinations(range(n), r):
            left = tuple(items[i] for i in left_idx)
            right = tuple(items[i] for i in range(n) if i not in left_idx)
            for a in _shapes(left):
                for b in _shapes(right):
                    for op in ("|", "-"):
                        out.add(_canon(Combo(op, (a, b))))
    return out


def enumerate_networks(dampers: int = 1, inerters: int = 1, springs: int = 1) -> list[Network]:
    """Every distinct strut with at least one damper and at most ``dampers`` dampers,
    ``inerters`` inerters and ``springs`` extra springs that the structural filter accepts,
    smallest first (then by text)."""
    for name, v in (("dampers", dampers), ("inerters", inerters), ("springs", springs)):
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise NetworkError(f"budget: {name} = {v!r} must be a whole number >= 0")
    if dampers < 1:
        raise NetworkError(f"budget: dampers = {dampers}: a strut needs at least one damper (allowed: 1 or more)")
    if dampers + inerters + springs > 6:
        raise NetworkError(f"budget of {dampers + inerters + springs} elements: at most 6 (the count of networks "
                           "grows beyond what a search can fit)")
    found = {}
    for nc in range(1, dampers + 1):
        for nb in range(inerters + 1):
            for nk in range(springs + 1):
                for root in _shapes(("c",) * nc + ("b",) * nb + ("k",) * nk):
                    net = Network(root)
                    if not net.problems():
                        found[net.text] = net
    return sorted(found.values(), key=lambda n: (n.size, n.text))
