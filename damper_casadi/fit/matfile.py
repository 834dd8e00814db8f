"""A fit's result as a MATLAB ``.mat`` file (``solve --out`` / ``run --out`` write
``<stage>.mat``), through ``scipy.io.savemat``; the helpers that turn names and string lists
into MATLAB's (struct field names, cell arrays), shared with the MATLAB export."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from damper_casadi.errors import DamperCasadiError


def cell_array(names) -> np.ndarray:
    """A list of strings as a MATLAB cell array (scipy.io.savemat writes an object array so)."""
    out = np.empty((len(names),), dtype=object)
    out[:] = [str(n) for n in names]
    return out


def mat_field(name: str) -> str:
    """A MATLAB struct field name (letters, digits, '_'; starting with a letter; at most 63)."""
    import re

    s = re.sub(r"\W", "_", str(name))
    if not s or not s[0].isalpha():
        s = "x_" + s
    return s[:63]


def write_result_mat(result, path: Path, model) -> None:
    """A fit as a ``.mat`` file (``scipy.io.savemat``), written atomically: ``problem``,
    ``status``, ``success``, ``objective`` and its ``objective_unit``, the free ``params`` and
    the ``fixed`` ones (structs, SI), and ``trajectory``: ``t`` [s] and one field per state,
    output and input (``tyre_lf_load``, ``input_ay``; MATLAB's names: ``.`` as ``_``), with
    ``trajectory.columns`` / ``trajectory.units`` giving each field's original name and unit."""
    from scipy.io import savemat

    from damper_casadi.textfile import atomic_output

    data = {"problem": result.problem, "model": model.name, "status": result.status,
            "success": bool(result.success), "objective": float(result.objective),
            "objective_unit": str(result.objective_unit), "iterations": int(result.iterations),
            "params": {mat_field(k): float(v) for k, v in result.params.items()},
            "fixed": {mat_field(k): float(v) for k, v in result.fixed.items()}}
    tr = result.trajectory
    if tr is not None:
        dyn = model.dynamics
        head, cols = tr.columns(dyn.output_units, [i.unit for i in model.topology.inputs])
        fields, units, names = {}, [], []
        for j, h in enumerate(head):
            name, _, unit = h.partition(" [")
            key = "t" if j == 0 else mat_field(name)
            if key in fields:  # two names that MATLAB spells alike ("a.b", "a_b"): keep both
                key = mat_field(f"{key}_{j}")
            fields[key] = np.asarray(cols[:, j], dtype=float)
            names.append(name)
            units.append(unit.rstrip("]"))
        fields["columns"], fields["units"] = cell_array(names), cell_array(units)
        data["trajectory"] = fields
    with atomic_output(path, "result output", DamperCasadiError) as tmp:
        savemat(str(tmp), data, long_field_names=True, do_compression=True)
