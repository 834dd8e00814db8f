"""The C templates of ``codegen/templates/`` filled in (the export's example and the FMU's
interface)."""

from __future__ import annotations

from damper_casadi.errors import CodegenError


def fill_template(name: str, **values) -> str:
    """The C template ``templates/<name>`` with each ``@key@`` replaced by ``values[key]``.

    Raises
    ------
    CodegenError
        A placeholder without a value, or a value without a placeholder."""
    import re
    from importlib import resources

    text = resources.files("damper_casadi.codegen").joinpath("templates", name).read_text()
    keys = set(re.findall(r"@([a-z_]+)@", text))
    if keys != set(values):
        raise CodegenError(f"template {name}: placeholders {sorted(keys)} but values for {sorted(values)}")
    return re.sub(r"@([a-z_]+)@", lambda m: str(values[m.group(1)]), text)
