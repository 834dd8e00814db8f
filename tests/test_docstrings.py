"""#24 item 3 (in part): every public callable of the front door (``damper_casadi.__all__``) and
every public method of its classes has a docstring, and a function's docstring names each of
its parameters (python-control's docstring test is the model)."""

import inspect

import damper_casadi as dc


def _own_methods(cls):
    for name, f in inspect.getmembers(cls, predicate=inspect.isfunction):
        if not name.startswith("_") and f.__qualname__ == f"{cls.__qualname__}.{name}":
            yield name, f


def _problems():
    out = []
    for name in dc.__all__:
        if name == "__version__":  # a string: its "docstring" is str's
            continue
        obj = getattr(dc, name)
        targets = [(name, obj)]
        if inspect.isclass(obj):
            targets += [(f"{name}.{m}", f) for m, f in _own_methods(obj)]
        for label, t in targets:
            doc = inspect.getdoc(t) or ""
            if not doc.strip():
                out.append(f"{label}: no docstring")
                continue
            lines = doc.splitlines()
            if not inspect.isclass(t) or t.__doc__:  # numpydoc: one summary line, then a blank line
                if not lines[0].rstrip().endswith((".", ":")) or (len(lines) > 1 and lines[1].strip()):
                    out.append(f"{label}: no one-line summary (a sentence, then a blank line)")
            if not (inspect.isfunction(t) or inspect.ismethod(t)):
                continue
            sig = inspect.signature(t)
            params = [p for p, v in sig.parameters.items() if p not in ("self", "cls") and not p.startswith("_")
                      and v.kind not in (v.VAR_POSITIONAL, v.VAR_KEYWORD)]
            missing = [p for p in params if p not in doc]
            if missing:
                out.append(f"{label}: its docstring does not name {', '.join(missing)}")
    return out


def test_every_public_callable_of_the_front_door_documents_itself_and_its_parameters():
    assert len(dc.__all__) >= 40
    assert _problems() == []


def test_the_check_finds_what_it_must():
    def f(a, b):
        """Only ``a``."""

    class C:
        def m(self):
            pass

    import damper_casadi

    saved = list(damper_casadi.__all__)
    try:
        damper_casadi.__all__.extend(["_T_f", "_T_C"])
        damper_casadi._T_f, damper_casadi._T_C = f, C
        C.__doc__ = "A class."
        probs = _problems()
        assert "_T_f: its docstring does not name b" in probs and "_T_C.m: no docstring" in probs
        f.__doc__ = "Only ``a``, and its docstring runs\n    on without a summary line."
        assert "_T_f: no one-line summary (a sentence, then a blank line)" in _problems()
    finally:
        damper_casadi.__all__[:] = saved
        del damper_casadi._T_f, damper_casadi._T_C
